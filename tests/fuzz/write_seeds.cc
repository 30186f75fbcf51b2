// Writes the step_fuzzer seed corpus (tests/fuzz/corpus/step/) from the
// scenario files: for each scenario a few StepFuzzInput messages (binary)
// that create a session the way ship_sim does and then step it along the
// reference with a retry, a rejected step, updates, a restart, a corrupted
// snapshot and an import, in several controller variants. Also writes
// scenario_fuzzer's dictionary: every field and enum name a Scenario holds.
//
//   fuzz_write_seeds SCENARIO_DIR OUT_DIR DICT_FILE   (scripts/fuzz.sh --write-seeds)
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <functional>
#include <set>
#include <string>
#include <vector>

#include "google/protobuf/descriptor.h"
#include "step_fuzz_input.pb.h"

#include "config/config_convert.h"
#include "session/session.h"
#include "sim/scenario.h"

namespace shipctl {
namespace {

namespace fs = std::filesystem;
using v1::fuzz::Action;
using v1::fuzz::StepFuzzInput;

struct Variant {
  const char* name;
  std::function<void(v1::CreateSessionRequest&)> apply;
  bool preview = false;  // no path: every step carries reference_preview
};

// Steps a client would send: the reference's pose plus the initial offset.
class Steps {
 public:
  Steps(const v1::CreateSessionRequest& create, const sim::v1::Scenario& scenario, bool preview)
      : create_(create), preview_(preview) {
    absl::StatusOr<v1::ControllerConfig> c = EffectiveControllerConfig(create.config());
    ta_ = c.ok() ? c->sample_time_s() : 0.5;
    horizon_ = c.ok() ? static_cast<int>(c->mpc().horizon()) : 20;
    reference_ = *ToReference(scenario.path());
    offset_ = ToVector(scenario.initial_pose()) - reference_->Sample(0).pose;
  }

  v1::StepRequest At(int k) const {
    const double t = k * ta_;
    v1::StepRequest r;
    r.set_seq(static_cast<uint64_t>(k));
    r.set_t_s(t);
    if (k == 2) {
      r.set_pose_missing(true);
    } else {
      *r.mutable_pose() = ToPose(reference_->Sample(t).pose + offset_ * (1.0 - 0.05 * k));
    }
    r.set_want_prediction(k == 4);
    if (preview_) {
      for (int i = 1; i <= horizon_; ++i) {
        *r.add_reference_preview() = ToPose(reference_->Sample(t + i * ta_).pose);
      }
    }
    return r;
  }

 private:
  v1::CreateSessionRequest create_;
  bool preview_;
  double ta_ = 0.5;
  int horizon_ = 20;
  std::shared_ptr<const control::Reference> reference_;
  control::Vector3d offset_;
};

void AddStep(StepFuzzInput& in, const v1::StepRequest& r) { *in.add_actions()->mutable_step() = r; }

StepFuzzInput Script(const v1::CreateSessionRequest& create, const sim::v1::Scenario& scenario,
                     bool preview) {
  const Steps steps(create, scenario, preview);
  StepFuzzInput in;
  *in.mutable_create() = create;
  for (int k = 0; k <= 5; ++k) AddStep(in, steps.At(k));
  AddStep(in, steps.At(5));  // a retry
  v1::StepRequest backwards = steps.At(6);
  backwards.set_t_s(steps.At(5).t_s());  // rejected: time not increasing
  AddStep(in, backwards);

  v1::UpdateSessionRequest bounds;
  bounds.set_update_bounds(true);
  bounds.mutable_bounds()->mutable_min()->set_surge_n(-1.5e5);
  bounds.mutable_bounds()->mutable_min()->set_yaw_nm(-2e5);
  bounds.mutable_bounds()->mutable_max()->set_surge_n(1.5e5);
  bounds.mutable_bounds()->mutable_max()->set_yaw_nm(2e5);
  *in.add_actions()->mutable_update() = bounds;
  if (create.config().kind() != v1::CONTROLLER_KIND_LOS_PID) {
    v1::UpdateSessionRequest weights;
    weights.set_update_weights(true);
    weights.mutable_mpc()->mutable_q()->set_x(2);
    weights.mutable_mpc()->mutable_q()->set_y(2);
    weights.mutable_mpc()->mutable_q()->set_psi(50);
    weights.mutable_mpc()->set_reference_gain(0.2);
    *in.add_actions()->mutable_update() = weights;
  }
  for (int k = 6; k <= 7; ++k) AddStep(in, steps.At(k));
  in.add_actions()->set_restart(true);
  for (int k = 8; k <= 9; ++k) AddStep(in, steps.At(k));
  if (!preview) {
    v1::UpdateSessionRequest path;
    path.set_update_path(true);
    *path.mutable_path() = scenario.path();
    path.mutable_path()->mutable_start()->set_y_m(scenario.path().start().y_m() + 5);
    *in.add_actions()->mutable_update() = path;
  }
  AddStep(in, steps.At(10));
  v1::fuzz::StateEdit* edit = in.add_actions()->mutable_corrupt()->add_edits();
  edit->set_index(3);
  edit->set_value(1e300);
  AddStep(in, steps.At(11));
  return in;
}

// A session stepped in this process, exported, and imported by the input.
StepFuzzInput ImportScript(const v1::CreateSessionRequest& create, const sim::v1::Scenario& scenario) {
  const Steps steps(create, scenario, false);
  std::unique_ptr<Session> s = *Session::Create(create);
  for (int k = 0; k <= 5; ++k) (void)s->Step(steps.At(k));
  StepFuzzInput in;
  *in.mutable_create() = create;
  v1::SessionSnapshot snap = s->Snapshot();
  snap.mutable_last_reply()->clear_compute_time_us();  // wall time: keep the seed reproducible
  *in.add_actions()->mutable_import() = snap;
  for (int k = 6; k <= 8; ++k) AddStep(in, steps.At(k));
  return in;
}

// Outlier shapes: an established session hit by GNSS glitches 1 ms, 20 ms
// and 0.5 s after a sample (5 m, 1 km, 1e155 m, DBL_MAX), a burst, and a
// persistent 1 km shift long enough to re-initialise the estimates.
StepFuzzInput OutlierScript(const v1::CreateSessionRequest& create, const sim::v1::Scenario& scenario) {
  const Steps steps(create, scenario, false);
  StepFuzzInput in;
  *in.mutable_create() = create;
  uint64_t seq = 0;
  const auto step = [&](v1::StepRequest r, double dt, double dx) {
    r.set_seq(seq++);
    r.set_t_s(r.t_s() + dt);
    r.mutable_pose()->set_x_m(r.pose().x_m() + dx);
    AddStep(in, r);
  };
  int k = 0;
  for (; k <= 12; ++k) step(steps.At(k), 0, 0);
  for (double glitch : {5.0, 1e3, 1e155, 1.7976931348623157e308}) {
    for (double dt : {0.001, 0.02}) {
      step(steps.At(k - 1), dt, glitch);
      step(steps.At(k++), 0, 0);
    }
    step(steps.At(k++), 0, glitch);  // in place of a sample
    step(steps.At(k++), 0, 0);
  }
  for (int b = 0; b < 4; ++b) step(steps.At(k++), 0, 30.0 + 5 * b);  // a burst
  for (int b = 0; b < 14; ++b) step(steps.At(k++), 0, 1e3);          // a persistent shift
  in.add_actions()->set_restart(true);
  for (int b = 0; b < 4; ++b) step(steps.At(k++), 0, 0);
  return in;
}

// Field and enum value names reachable from `d`, into `names`.
void CollectNames(const google::protobuf::Descriptor* d, std::set<std::string>& names,
                  std::set<const google::protobuf::Descriptor*>& seen) {
  if (!seen.insert(d).second) return;
  for (int i = 0; i < d->field_count(); ++i) {
    const google::protobuf::FieldDescriptor* f = d->field(i);
    names.insert(f->name());
    if (f->message_type() != nullptr) CollectNames(f->message_type(), names, seen);
    if (f->enum_type() != nullptr) {
      for (int j = 0; j < f->enum_type()->value_count(); ++j) {
        names.insert(f->enum_type()->value(j)->name());
      }
    }
  }
}

bool WriteDictionary(const std::string& path) {
  std::set<std::string> names;
  std::set<const google::protobuf::Descriptor*> seen;
  CollectNames(sim::v1::Scenario::descriptor(), names, seen);
  std::ofstream out(path);
  out << "# libFuzzer dictionary for scenario_fuzzer, written by fuzz_write_seeds: the field\n"
         "# and enum names of shipctl.sim.v1.Scenario, text-format punctuation, special numbers.\n";
  for (const std::string& n : names) out << '"' << n << "\"\n";
  for (const char* tok : {"{", "}", ":", "#", "nan", "inf", "-inf", "1e308", "-1e308", "1e-300",
                          "4.9e-324", "18446744073709551615", "true", "false", "\\x0a"}) {
    out << '"' << tok << "\"\n";
  }
  std::printf("%s (%zu names)\n", path.c_str(), names.size());
  return static_cast<bool>(out);
}

int Main(int argc, char** argv) {
  if (argc != 4) {
    std::fprintf(stderr, "usage: %s SCENARIO_DIR OUT_DIR DICT_FILE\n", argv[0]);
    return 2;
  }
  if (!WriteDictionary(argv[3])) return 1;
  std::vector<fs::path> files;
  for (const auto& e : fs::directory_iterator(argv[1])) {
    if (e.path().extension() == ".textproto") files.push_back(e.path());
  }
  std::sort(files.begin(), files.end());
  fs::create_directories(argv[2]);

  const std::vector<Variant> variants = {
      {"base", [](v1::CreateSessionRequest&) {}},
      {"ekf",
       [](v1::CreateSessionRequest& c) {
         c.mutable_config()->set_observer(v1::OBSERVER_KIND_EKF);
       }},
      {"los_pid",
       [](v1::CreateSessionRequest& c) {
         c.mutable_config()->set_kind(v1::CONTROLLER_KIND_LOS_PID);
       }},
      {"ga",
       [](v1::CreateSessionRequest& c) {
         v1::MpcConfig& m = *c.mutable_config()->mutable_mpc();
         m.set_solver(v1::SOLVER_KIND_GA);
         m.set_horizon(10);
         m.set_control_horizon(1);
         m.mutable_ga()->set_population(8);
         m.mutable_ga()->set_generations(4);
       }},
      {"paper_mode",
       [](v1::CreateSessionRequest& c) {
         c.mutable_config()->mutable_mpc()->set_linearization(v1::LINEARIZATION_MODE_PAPER);
       }},
      {"preview",
       [](v1::CreateSessionRequest& c) {
         c.clear_path();
         c.mutable_config()->mutable_mpc()->set_horizon(8);
         c.mutable_config()->mutable_mpc()->set_control_horizon(4);
       },
       true},
  };

  int written = 0;
  const auto write = [&](const std::string& name, const StepFuzzInput& in) {
    const fs::path out = fs::path(argv[2]) / (name + ".pb");
    std::ofstream(out, std::ios::binary) << in.SerializeAsString();
    std::printf("%s (%zu bytes)\n", out.c_str(), in.ByteSizeLong());
    ++written;
  };
  for (const fs::path& f : files) {
    absl::StatusOr<sim::v1::Scenario> scenario = sim::LoadScenarioFile(f.string());
    if (!scenario.ok()) {
      std::fprintf(stderr, "%s\n", scenario.status().ToString().c_str());
      return 1;
    }
    // An open-loop manoeuvre (sim/scenarios/zigzag.textproto) creates no session.
    if (scenario->has_manoeuvre()) continue;
    v1::CreateSessionRequest create;  // as sim/runner.cc builds it
    *create.mutable_config() = scenario->controller();
    *create.mutable_path() = scenario->path();
    *create.mutable_initial_pose() = scenario->initial_pose();
    create.set_label(scenario->name());
    const std::string stem = f.stem().string();
    // Every variant of the paper scenario; the others in their own configuration only.
    for (const Variant& v : variants) {
      if (stem != "paper" && std::string(v.name) != "base") continue;
      v1::CreateSessionRequest c = create;
      v.apply(c);
      write(stem + "-" + v.name, Script(c, *scenario, v.preview));
    }
    write(stem + "-import", ImportScript(create, *scenario));
    if (stem == "paper") {
      for (const Variant& v : variants) {
        if (v.preview) continue;
        v1::CreateSessionRequest c = create;
        v.apply(c);
        write(stem + "-outliers-" + v.name, OutlierScript(c, *scenario));
      }
    }
  }

  // Huge-request shapes, which the server bounds (--max_path_points,
  // --max_label_bytes) but a Session takes: a long waypoint path stepped
  // through a restart (its compact storage and its rebuilt snapshot), and
  // a label far beyond the server's cap.
  const auto steps = [](StepFuzzInput& in, uint64_t from, uint64_t to) {
    for (uint64_t k = from; k < to; ++k) {
      v1::StepRequest r;
      r.set_seq(k);
      r.set_t_s(0.5 * static_cast<double>(k));
      r.mutable_pose()->set_x_m(2.0 * static_cast<double>(k));
      AddStep(in, r);
    }
  };
  {
    StepFuzzInput in;
    v1::CreateSessionRequest& c = *in.mutable_create();
    c.mutable_config()->mutable_mpc()->set_horizon(10);
    for (int i = 0; i < 1000; ++i) {
      v1::Waypoint* w = c.mutable_path()->add_waypoints();
      w->set_t_s(i);
      w->set_x_m(4.0 * i);
      w->set_y_m(50.0 * std::sin(0.01 * i));
    }
    steps(in, 0, 3);
    in.add_actions()->set_restart(true);
    steps(in, 3, 5);
    write("limits-many_waypoints", in);
  }
  {
    StepFuzzInput in;
    v1::CreateSessionRequest& c = *in.mutable_create();
    c.mutable_config()->mutable_mpc()->set_horizon(10);
    v1::LineSegment* line = c.mutable_path()->add_segments()->mutable_line();
    line->set_length_m(1000);
    line->set_speed_mps(4);
    c.set_label(std::string(8192, 'L'));
    steps(in, 0, 2);
    in.add_actions()->set_restart(true);
    steps(in, 2, 3);
    write("limits-huge_label", in);
  }
  return written > 0 ? 0 : 1;
}

}  // namespace
}  // namespace shipctl

int main(int argc, char** argv) { return shipctl::Main(argc, argv); }
