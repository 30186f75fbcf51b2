// The parameter table (config/parameters.h): it covers every scalar field of
// ControllerConfig exactly once, EffectiveControllerConfig fills its defaults
// and refuses a value just outside each of its ranges naming the field, the
// control library's own config structs default to the same numbers, and
// docs/configuration.md is its rendering.
#include "config/parameters.h"

#include <cmath>
#include <fstream>
#include <limits>
#include <map>
#include <set>
#include <sstream>
#include <string>
#include <vector>

#include "absl/strings/str_cat.h"
#include "config/config_convert.h"
#include "control/delay_compensated_estimator.h"
#include "control/direct_observer.h"
#include "control/disturbance_estimator.h"
#include "control/ekf_observer.h"
#include "control/ga_solver.h"
#include "control/limits.h"
#include "control/los_pid_controller.h"
#include "control/mpc_controller.h"
#include "control/pose_gate.h"
#include "control/prediction.h"
#include "google/protobuf/descriptor.h"
#include "google/protobuf/message.h"
#include <gtest/gtest.h>

#include "tests/testing/requests.h"

namespace shipctl {
namespace {

using google::protobuf::Descriptor;
using google::protobuf::FieldDescriptor;
using google::protobuf::Message;

constexpr double kInf = std::numeric_limits<double>::infinity();
constexpr double kDegToRad = 0.017453292519943295;

void CollectLeaves(const Descriptor* d, const std::string& prefix, std::vector<std::string>* out) {
  for (int i = 0; i < d->field_count(); ++i) {
    const FieldDescriptor* f = d->field(i);
    ASSERT_FALSE(f->is_repeated()) << prefix << f->name() << ": a list has no table entry";
    if (f->cpp_type() == FieldDescriptor::CPPTYPE_MESSAGE) {
      CollectLeaves(f->message_type(), prefix + f->name() + ".", out);
    } else {
      out->push_back(prefix + f->name());
    }
  }
}

TEST(ParametersTest, EveryScalarFieldHasExactlyOneEntry) {
  std::vector<std::string> leaves;
  CollectLeaves(v1::ControllerConfig::descriptor(), "", &leaves);
  std::map<std::string, int> entries;
  for (const Parameter& p : ControllerParameters()) ++entries[std::string(p.path)];
  for (const std::string& leaf : leaves) {
    EXPECT_EQ(entries[leaf], 1) << leaf << " needs exactly one entry in config/parameters.cc";
  }
  const std::set<std::string> fields(leaves.begin(), leaves.end());
  for (const auto& [path, n] : entries) {
    EXPECT_TRUE(fields.count(path)) << path << " is not a scalar field of ControllerConfig";
  }
  for (const Parameter& p : ControllerParameters()) {
    EXPECT_FALSE(p.doc.empty()) << p.path;
    EXPECT_EQ(p.derive == nullptr, p.rule.empty())
        << p.path << ": a derived default needs its rule";
    if (!p.min_field.empty()) {
      EXPECT_TRUE(fields.count(std::string(p.min_field))) << p.path;
    }
    EXPECT_EQ(FindParameter(p.path), &p);
  }
  EXPECT_EQ(FindParameter("mpc.no_such_field"), nullptr);
}

TEST(ParametersTest, TheDefaultsAreWhatEffectiveControllerConfigFills) {
  for (const bool ekf : {false, true}) {
    v1::ControllerConfig c;
    if (ekf) c.set_observer(v1::OBSERVER_KIND_EKF);
    absl::StatusOr<v1::ControllerConfig> e = EffectiveControllerConfig(c);
    ASSERT_TRUE(e.ok()) << e.status();
    for (const Parameter& p : ControllerParameters()) {
      if (ekf && p.path == "observer") continue;
      // ekf.measurement_noise reads whether the sigmas after it were given.
      const double want = p.derive != nullptr ? p.derive(p.path == "ekf.measurement_noise" ? c : *e)
                                              : p.default_value;
      EXPECT_EQ(ParameterValue(*e, p.path), want) << p.path << (ekf ? " with the EKF" : "");
      // And the default lies in its range.
      EXPECT_TRUE(CheckRange(p, *e).ok()) << CheckRange(p, *e);
    }
  }
  // A few derived ones, by number.
  v1::ControllerConfig c;
  c.mutable_mpc()->set_horizon(50);
  c.set_sample_time_s(20);
  absl::StatusOr<v1::ControllerConfig> e = EffectiveControllerConfig(c);
  ASSERT_TRUE(e.ok()) << e.status();
  EXPECT_EQ(e->mpc().control_horizon(), 50u);
  EXPECT_EQ(e->max_step_gap_s(), 80.0);
  EXPECT_EQ(e->mpc().qp().max_iterations(), 800u);
  EXPECT_EQ(e->pose_gate().max_speed_mps(), 2.0 * 2e5 / 215e2 + 5.0);
  EXPECT_EQ(e->pose_gate().heading_gate_deg(), 30.0);
}

// The defaults sized by the vessel are the paper's numbers at the paper's
// ship exactly (every figure in docs/ was run with them), and scale with
// another vessel's bounds, masses and damping.
TEST(ParametersTest, TheVesselSizedDefaultsAreThePapersNumbersAtThePapersShip) {
  v1::ControllerConfig c;
  c.set_observer(v1::OBSERVER_KIND_EKF);
  for (const bool explicit_vessel : {false, true}) {
    if (explicit_vessel) {
      *c.mutable_ship() = test_support::PapersShip();
      c.mutable_bounds()->mutable_min()->set_surge_n(-2e5);
      c.mutable_bounds()->mutable_max()->set_surge_n(2e5);
      c.mutable_bounds()->mutable_min()->set_yaw_nm(-3e5);
      c.mutable_bounds()->mutable_max()->set_yaw_nm(3e5);
    }
    absl::StatusOr<v1::ControllerConfig> e = EffectiveControllerConfig(c);
    ASSERT_TRUE(e.ok()) << e.status();
    EXPECT_EQ(e->mpc().q().x(), 1.0);
    EXPECT_EQ(e->mpc().q().y(), 1.0);
    EXPECT_EQ(e->mpc().r().surge(), 0.001);
    EXPECT_EQ(e->mpc().r().yaw(), 0.001);
    EXPECT_EQ(e->ekf().velocity_process_sigma(), 0.01);
    EXPECT_EQ(e->ekf().yaw_rate_process_sigma(), 0.001);
    EXPECT_EQ(e->ekf().disturbance_process_sigma(), 2000.0);
    EXPECT_EQ(e->ekf().surge_disturbance_process_sigma(), 1500.0);
    EXPECT_EQ(e->ekf().initial_velocity_sigma_mps(), 2.0);
    EXPECT_EQ(e->ekf().initial_yaw_rate_sigma_radps(), 0.02);
    EXPECT_EQ(e->ekf().initial_disturbance_sigma(), 3e4);
  }
}

// A 2 m, 80 kg twin-thruster boat (the figures of tests/vessel_defaults_test.cc).
v1::ControllerConfig SmallBoat() {
  v1::ControllerConfig c;
  v1::ShipParameters* s = c.mutable_ship();
  s->set_m11_kg(90);
  s->set_m22_kg(130);
  s->set_m33_kgm2(30);
  s->set_d11_kgps(50);
  s->set_d22_kgps(150);
  s->set_d33_kgm2ps(20);
  c.mutable_bounds()->mutable_min()->set_surge_n(-50);
  c.mutable_bounds()->mutable_max()->set_surge_n(100);
  c.mutable_bounds()->mutable_min()->set_yaw_nm(-20);
  c.mutable_bounds()->mutable_max()->set_yaw_nm(20);
  return c;
}

TEST(ParametersTest, TheVesselSizedDefaultsScaleWithTheVessel) {
  v1::ControllerConfig c = SmallBoat();
  c.set_observer(v1::OBSERVER_KIND_EKF);
  absl::StatusOr<v1::ControllerConfig> e = EffectiveControllerConfig(c);
  ASSERT_TRUE(e.ok()) << e.status();
  // Per the square of the larger |bound|: 0.001 per (2e5 N)^2 -> per (100 N)^2.
  EXPECT_DOUBLE_EQ(e->mpc().r().surge(), 0.001 * 2000 * 2000);
  EXPECT_DOUBLE_EQ(e->mpc().r().yaw(), 0.001 * 15000 * 15000);
  // Per the radius of gyration squared: 636e5 / 120e3 m^2 at the paper's ship, 1 m^2 here.
  EXPECT_DOUBLE_EQ(e->mpc().q().x(), (636e5 / 120e3) / (30.0 / 90));
  EXPECT_DOUBLE_EQ(e->mpc().q().y(), (636e5 / 120e3) / (30.0 / 90));
  EXPECT_EQ(e->mpc().q().psi(), 100.0);
  // Peak accelerations 100 / 90 m/s^2 and 20 / 30 rad/s^2; per sqrt(s), the
  // damping time constants 90 / 50 s and 30 / 20 s.
  const double surge_time = std::sqrt((90.0 / 50) / (120e3 / 215e2));
  const double yaw_time = std::sqrt((30.0 / 20) / (636e5 / 802e4));
  EXPECT_DOUBLE_EQ(e->ekf().velocity_process_sigma(),
                   0.01 * (100.0 / 90) / (2e5 / 120e3) * surge_time);
  EXPECT_DOUBLE_EQ(e->ekf().yaw_rate_process_sigma(),
                   0.001 * (20.0 / 30) / (3e5 / 636e5) * yaw_time);
  EXPECT_DOUBLE_EQ(e->ekf().disturbance_process_sigma(), 2000 * 20 / 3e5 / yaw_time);
  EXPECT_DOUBLE_EQ(e->ekf().surge_disturbance_process_sigma(), 1500 * 100 / 2e5 / surge_time);
  // Steady speeds at full input 2 m/s and 1 rad/s.
  EXPECT_DOUBLE_EQ(e->ekf().initial_velocity_sigma_mps(), 2.0 * 2 / (2e5 / 215e2));
  EXPECT_DOUBLE_EQ(e->ekf().initial_yaw_rate_sigma_radps(), 0.02 * 1 / (3e5 / 802e4));
  EXPECT_DOUBLE_EQ(e->ekf().initial_disturbance_sigma(), 3e4 * 100 / 3e5);
  // The ranges follow the defaults: 1000x the default is accepted, beyond
  // it refused, with this vessel's numbers in the message.
  const double def = e->ekf().disturbance_process_sigma();
  c.mutable_ekf()->set_disturbance_process_sigma(def * 1000);
  EXPECT_TRUE(EffectiveControllerConfig(c).ok()) << EffectiveControllerConfig(c).status();
  c.mutable_ekf()->set_disturbance_process_sigma(2000);  // the paper's figure: 6,500x
  absl::Status s = EffectiveControllerConfig(c).status();
  EXPECT_EQ(s.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(s.message(),
            absl::StrCat("ekf.disturbance_process_sigma must be in [default / 1000, "
                         "default x 1000] (here [",
                         def / 1000, ", ", def * 1000, "]) N m per sqrt(s), got 2000"));
  // Explicit values are kept.
  c = SmallBoat();
  c.mutable_mpc()->mutable_r()->set_surge(1e6);
  c.mutable_mpc()->mutable_r()->set_yaw(2e6);
  c.mutable_mpc()->mutable_q()->set_x(1);
  c.mutable_mpc()->mutable_q()->set_y(1);
  c.mutable_mpc()->mutable_q()->set_psi(100);
  c.set_observer(v1::OBSERVER_KIND_EKF);
  c.mutable_ekf()->set_yaw_rate_process_sigma(0.05);
  e = EffectiveControllerConfig(c);
  ASSERT_TRUE(e.ok()) << e.status();
  EXPECT_EQ(e->mpc().r().surge(), 1e6);
  EXPECT_EQ(e->mpc().r().yaw(), 2e6);
  EXPECT_EQ(e->ekf().yaw_rate_process_sigma(), 0.05);
}

// Some of the six ShipParameters set and others 0 is refused, naming the
// ones left 0: the defaults are the paper's ship (m33 = 6.36e7 kg m^2) and
// would silently complete an 80 kg boat with it.
TEST(ParametersTest, APartialShipIsRefusedNamingTheFieldsLeftZero) {
  v1::ControllerConfig c;
  c.mutable_ship()->set_m11_kg(80);
  absl::Status s = EffectiveControllerConfig(c).status();
  EXPECT_EQ(s.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(s.message(),
            "ship: give all of its fields or none; ship.m22_kg, ship.m33_kgm2, ship.d11_kgps, "
            "ship.d22_kgps, ship.d33_kgm2ps are 0 (unset) while others are set (the defaults "
            "are the paper's ship, whose figures do not mix with another vessel's)");
  c = SmallBoat();
  c.mutable_ship()->set_d33_kgm2ps(0);
  s = EffectiveControllerConfig(c).status();
  EXPECT_EQ(s.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_NE(s.message().find("ship.d33_kgm2ps is 0 (unset)"), std::string::npos) << s;
  EXPECT_EQ(s.message().find("m11"), std::string::npos) << s;
  // The same through ToShipParams (the simulator's plant).
  EXPECT_EQ(ToShipParams(c.ship()).status().code(), absl::StatusCode::kInvalidArgument);
  // All six or none are fine.
  EXPECT_TRUE(EffectiveControllerConfig(SmallBoat()).ok());
  EXPECT_TRUE(EffectiveControllerConfig(v1::ControllerConfig()).ok());
  EXPECT_TRUE(ToShipParams(v1::ShipParameters()).ok());
}

// Sets `path` in `c` (an effective config) to `v`.
void SetValue(v1::ControllerConfig* c, absl::string_view path, double v) {
  Message* m = c;
  const std::string full(path);
  std::stringstream parts(full);
  std::string part;
  std::vector<std::string> names;
  while (std::getline(parts, part, '.')) names.push_back(part);
  for (size_t i = 0; i + 1 < names.size(); ++i) {
    m = m->GetReflection()->MutableMessage(m, m->GetDescriptor()->FindFieldByName(names[i]));
  }
  const FieldDescriptor* f = m->GetDescriptor()->FindFieldByName(names.back());
  switch (f->cpp_type()) {
    case FieldDescriptor::CPPTYPE_DOUBLE:
      return m->GetReflection()->SetDouble(m, f, v);
    case FieldDescriptor::CPPTYPE_UINT32:
      return m->GetReflection()->SetUInt32(m, f, static_cast<uint32_t>(v));
    case FieldDescriptor::CPPTYPE_UINT64:
      return m->GetReflection()->SetUInt64(m, f, static_cast<uint64_t>(v));
    case FieldDescriptor::CPPTYPE_ENUM:
      return m->GetReflection()->SetEnumValue(m, f, static_cast<int>(v));
    default:
      FAIL() << path << " is not a number";
  }
}

TEST(ParametersTest, AValueJustOutsideEachRangeIsRefusedNamingTheField) {
  int checked = 0;
  for (const Parameter& p : ControllerParameters()) {
    v1::ControllerConfig given;
    if (p.range_with_ekf_only) given.set_observer(v1::OBSERVER_KIND_EKF);
    absl::StatusOr<v1::ControllerConfig> base = EffectiveControllerConfig(given);
    ASSERT_TRUE(base.ok()) << base.status();
    std::vector<double> outside;
    const FieldDescriptor* leaf = nullptr;
    {
      const Message* m = &*base;
      std::stringstream parts{std::string(p.path)};
      std::string part;
      std::vector<std::string> names;
      while (std::getline(parts, part, '.')) names.push_back(part);
      for (size_t i = 0; i + 1 < names.size(); ++i) {
        m = &m->GetReflection()->GetMessage(*m, m->GetDescriptor()->FindFieldByName(names[i]));
      }
      leaf = m->GetDescriptor()->FindFieldByName(names.back());
    }
    if (leaf->cpp_type() == FieldDescriptor::CPPTYPE_BOOL) continue;
    if (leaf->cpp_type() == FieldDescriptor::CPPTYPE_ENUM) {
      outside.push_back(leaf->enum_type()->value_count() + 5);
      outside.push_back(-1);
    } else if (leaf->cpp_type() == FieldDescriptor::CPPTYPE_UINT32 ||
               leaf->cpp_type() == FieldDescriptor::CPPTYPE_UINT64) {
      if (p.min - 1 > 0) outside.push_back(p.min - 1);  // 0 takes the default
      if (p.max != kInf) outside.push_back(p.max + 1);
    } else {
      const ParameterRange range = RangeOf(p, *base);
      const double lo = range.lo;
      if (lo == -kInf) {
        outside.push_back(std::nan(""));
      } else if (!p.min_open) {
        outside.push_back(std::nextafter(lo, -kInf));
      } else if (lo != 0 || p.unset != Unset::kZero) {
        outside.push_back(lo);
      } else {
        outside.push_back(std::nextafter(0.0, -1.0));  // 0 takes the default
      }
      if (range.hi != kInf) {
        outside.push_back(p.max_open ? range.hi : std::nextafter(range.hi, kInf));
      }
      outside.push_back(kInf);
    }
    for (double v : outside) {
      v1::ControllerConfig c = *base;
      SetValue(&c, p.path, v);
      absl::StatusOr<v1::ControllerConfig> e = EffectiveControllerConfig(c);
      ASSERT_FALSE(e.ok()) << p.path << " = " << v << " was accepted";
      EXPECT_EQ(e.status().code(), absl::StatusCode::kInvalidArgument) << e.status();
      EXPECT_NE(e.status().message().find(std::string(p.path)), std::string::npos)
          << p.path << " = " << v << ": " << e.status();
      ++checked;
    }
  }
  EXPECT_GT(checked, 100);
}

TEST(ParametersTest, TheRangeMessagesComeFromTheTable) {
  v1::ControllerConfig c;
  c.set_sample_time_s(61);
  EXPECT_EQ(EffectiveControllerConfig(c).status().message(),
            "sample_time_s (Ta) must be in [0.001, 60] s, got 61");
  c = {};
  c.set_max_step_gap_s(0.25);
  EXPECT_EQ(EffectiveControllerConfig(c).status().message(),
            "max_step_gap_s must be in [sample_time_s, 600] s, got 0.25");
  c = {};
  c.mutable_pose_gate()->set_heading_gate_deg(181);
  EXPECT_EQ(EffectiveControllerConfig(c).status().message(),
            "pose_gate.heading_gate_deg must be in (0, 180] deg, got 181");
  c = {};
  c.mutable_ship()->set_d11_kgps(-1);
  EXPECT_EQ(EffectiveControllerConfig(c).status().message(), "ship.d11_kgps must be >= 0, got -1");
}

double TableDefault(absl::string_view path) {
  const Parameter* p = FindParameter(path);
  EXPECT_NE(p, nullptr) << path;
  if (p == nullptr) return std::nan("");
  if (p->derive == nullptr) return p->default_value;
  absl::StatusOr<v1::ControllerConfig> e = EffectiveControllerConfig(v1::ControllerConfig());
  return p->derive(*e);  // the default of a configuration that sets nothing
}

// A library user who builds the control structs directly gets the table's
// numbers (the structs cannot read the table: control/ knows no protobuf).
TEST(ParametersTest, TheControlLibraryStructsDefaultToTheTable) {
  const control::ShipParams ship;
  const control::InputBounds bounds;
  const control::PredictionConfig prediction;
  const control::MpcTuning tuning;
  const control::MpcConfig mpc;
  const control::GaSolverSettings ga;
  const control::EkfObserverConfig ekf;
  const control::LosPidConfig los;
  const control::PoseGateConfig gate;
  const control::DirectObserverConfig direct;
  const std::vector<std::pair<const char*, double>> pairs = {
      {"ship.m11_kg", ship.m11},
      {"ship.m22_kg", ship.m22},
      {"ship.m33_kgm2", ship.m33},
      {"ship.d11_kgps", ship.d11},
      {"ship.d22_kgps", ship.d22},
      {"ship.d33_kgm2ps", ship.d33},
      {"bounds.min.surge_n", bounds.min[0]},
      {"bounds.min.yaw_nm", bounds.min[1]},
      {"bounds.max.surge_n", bounds.max[0]},
      {"bounds.max.yaw_nm", bounds.max[1]},
      {"sample_time_s", prediction.sample_time_s},
      {"sample_time_s", los.sample_time_s},
      {"sample_time_s", direct.sample_time_s},
      {"mpc.horizon", prediction.horizon},
      {"mpc.control_horizon", prediction.control_horizon},
      {"mpc.q.x", tuning.q[0]},
      {"mpc.q.y", tuning.q[1]},
      {"mpc.q.psi", tuning.q[2]},
      {"mpc.r.surge", tuning.r[0]},
      {"mpc.r.yaw", tuning.r[1]},
      {"mpc.terminal_weight", tuning.terminal_weight},
      {"mpc.reference_gain", tuning.reference_gain},
      {"mpc.rate_max.surge_n", tuning.rate_max[0]},
      {"mpc.rate_max.yaw_nm", tuning.rate_max[1]},
      {"mpc.ga.population", ga.population},
      {"mpc.ga.generations", ga.generations},
      {"mpc.ga.seed", static_cast<double>(ga.seed)},
      {"estimator.compensate", mpc.compensate ? 1 : 0},
      {"estimator.lowpass_time_constant_s",
       control::DisturbanceEstimatorConfig{}.lowpass_time_constant_s},
      {"estimator.lowpass_time_constant_s",
       control::DelayCompensatedEstimatorConfig{}.lowpass_time_constant_s},
      {"mpc.course_fade_speed_mps", prediction.course_fade_speed_mps},
      {"estimator.slope_time_constant_s",
       control::DelayCompensatedEstimatorConfig{}.slope_time_constant_s},
      {"ekf.position_sigma_m", ekf.position_sigma_m},
      {"ekf.heading_sigma_deg", ekf.heading_sigma_deg},
      {"ekf.velocity_process_sigma", ekf.velocity_process_sigma},
      {"ekf.yaw_rate_process_sigma", ekf.yaw_rate_process_sigma},
      {"ekf.disturbance_process_sigma", ekf.disturbance_process_sigma},
      {"ekf.current_process_sigma", ekf.current_process_sigma},
      {"ekf.estimate_current", ekf.estimate_current ? 1 : 0},
      {"ekf.surge_disturbance_process_sigma", ekf.surge_disturbance_process_sigma},
      {"ekf.initial_velocity_sigma_mps", ekf.initial_velocity_sigma},
      {"ekf.initial_yaw_rate_sigma_radps", ekf.initial_yaw_rate_sigma},
      {"ekf.initial_disturbance_sigma", ekf.initial_disturbance_sigma},
      {"ekf.initial_current_sigma_mps", ekf.initial_current_sigma},
      {"ekf.noise_time_constant_s", ekf.noise_time_constant_s},
      {"ekf.max_position_sigma_m", ekf.max_position_sigma_m},
      {"ekf.max_heading_sigma_deg", ekf.max_heading_sigma_deg},
      {"los_pid.lookahead_m", los.lookahead_m},
      {"los_pid.heading_kp", los.heading_kp},
      {"los_pid.heading_ki", los.heading_ki},
      {"los_pid.heading_kd", los.heading_kd},
      {"los_pid.surge_kp", los.surge_kp},
      {"los_pid.surge_ki", los.surge_ki},
      {"los_pid.along_track_gain", los.along_track_gain},
      {"los_pid.max_speed_correction_mps", los.max_speed_correction},
      {"los_pid.feedforward_lead_s", los.feedforward_lead_s},
      {"los_pid.cross_track_integral_gain", los.cross_track_integral_gain},
      {"los_pid.compensate_current", los.compensate_current ? 1 : 0},
      {"pose_gate.position_gate_m", gate.position_gate_m},
      {"pose_gate.position_gate_growth_mps", gate.position_gate_growth_mps},
      {"pose_gate.heading_gate_deg", gate.heading_gate_rad / kDegToRad},
      {"pose_gate.heading_gate_growth_degps", gate.heading_gate_growth_radps / kDegToRad},
      {"pose_gate.reinitialize_after_s", gate.reinitialize_after_s},
  };
  for (const auto& [path, library] : pairs) {
    EXPECT_NEAR(TableDefault(path), library, 1e-12 * std::abs(library)) << path;
  }
  // The rules sized by the hull give the paper's ship exactly the fixed
  // values they replaced, so that its runs are the same bit for bit.
  EXPECT_EQ(TableDefault("mpc.course_fade_speed_mps"), 0.6);
  EXPECT_EQ(TableDefault("estimator.slope_time_constant_s"), 2.0);
  // The degrees convert to the library's radians exactly.
  EXPECT_EQ(TableDefault("pose_gate.heading_gate_deg") * kDegToRad, gate.heading_gate_rad);
  EXPECT_EQ(TableDefault("pose_gate.heading_gate_growth_degps") * kDegToRad,
            gate.heading_gate_growth_radps);
  // Deliberately different: the library's direct observer filters its
  // derivative (T = 0.1 s, its tests and the benchmarks use that), while a
  // session's direct observer feeds the delay-compensated estimator, which
  // undoes the lag of a plain backward difference best (T = 0).
  EXPECT_EQ(direct.filter_time_constant_s, 0.1);
  EXPECT_EQ(TableDefault("direct_observer.filter_time_constant_s"), 0.0);
  // The pose gate's envelope scales with the vessel in a session; the
  // library's fixed envelope is a plain fallback.
  EXPECT_GT(gate.max_speed_mps, 0.0);
}

TEST(ParametersTest, TheSampleTimeLimitIsTheControlLibrarys) {
  EXPECT_EQ(kMinSampleTimeS, control::kMinSampleTimeS);
  EXPECT_EQ(FindParameter("sample_time_s")->min, control::kMinSampleTimeS);
  EXPECT_EQ(FindParameter("sample_time_s")->max, control::kMaxSampleTimeS);
  EXPECT_EQ(FindParameter("mpc.horizon")->max, control::kMaxHorizon);
  for (double ta : {control::kMinSampleTimeS, control::kMaxSampleTimeS}) {
    control::PredictionConfig p;
    p.sample_time_s = ta;
    control::DirectObserverConfig d;
    d.sample_time_s = ta;
    control::LosPidConfig l;
    l.sample_time_s = ta;
    EXPECT_TRUE(p.Validate().ok()) << ta;
    EXPECT_TRUE(d.Validate().ok()) << ta;
    EXPECT_TRUE(l.Validate().ok()) << ta;
  }
  for (double ta : {std::nextafter(control::kMinSampleTimeS, 0.0),
                    std::nextafter(control::kMaxSampleTimeS, kInf), 0.0, std::nan("")}) {
    control::PredictionConfig p;
    p.sample_time_s = ta;
    control::DirectObserverConfig d;
    d.sample_time_s = ta;
    control::LosPidConfig l;
    l.sample_time_s = ta;
    EXPECT_EQ(p.Validate().code(), absl::StatusCode::kInvalidArgument) << ta;
    EXPECT_EQ(d.Validate().code(), absl::StatusCode::kInvalidArgument) << ta;
    EXPECT_EQ(l.Validate().code(), absl::StatusCode::kInvalidArgument) << ta;
  }
}

TEST(ParametersTest, TheReferenceDocIsTheTablesRendering) {
  std::ifstream in(std::string(SHIPCTL_SOURCE_DIR) + "/docs/configuration.md", std::ios::binary);
  ASSERT_TRUE(in) << "docs/configuration.md is missing";
  std::stringstream doc;
  doc << in.rdbuf();
  EXPECT_TRUE(doc.str() == ConfigurationReferenceMarkdown())
      << "docs/configuration.md is out of date: cmake --build build --target "
         "update_configuration_doc";
  for (const Parameter& p : ControllerParameters()) {
    EXPECT_NE(doc.str().find(absl::StrCat("`", p.path, "`")), std::string::npos) << p.path;
  }
}

}  // namespace
}  // namespace shipctl
