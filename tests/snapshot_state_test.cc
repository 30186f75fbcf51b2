// Session snapshots with the typed controller state (format 3): every
// controller kind and component round-trips exactly through the proto, a
// malformed state is refused naming its field, and the checked-in format-2
// (positional) snapshots written before the typed state still restore and
// give the reply the original session gave.
#include <fstream>
#include <functional>
#include <memory>
#include <string>
#include <vector>

#include "config/config_convert.h"
#include "control/angles.h"
#include "control/discretization.h"
#include "google/protobuf/util/message_differencer.h"
#include "session/session.h"
#include <gtest/gtest.h>

namespace shipctl {
namespace {

using google::protobuf::util::MessageDifferencer;

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

struct Kind {
  std::string name;
  std::function<void(v1::ControllerConfig*)> configure;
};

// One per controller and observer, which between them hold every component:
// the direct observer with the delay-compensated estimator (ltv_direct) or
// the plain one (paper), the EKF, MPC with QP and GA, LOS+PID, and the pose
// gate in each.
std::vector<Kind> Kinds() {
  return {
      {"ltv_direct", [](v1::ControllerConfig*) {}},
      {"ltv_ekf", [](v1::ControllerConfig* c) { c->set_observer(v1::OBSERVER_KIND_EKF); }},
      {"ltv_ekf_fixed",
       [](v1::ControllerConfig* c) {
         c->set_observer(v1::OBSERVER_KIND_EKF);
         c->mutable_ekf()->set_position_sigma_m(1.0);
       }},
      {"paper",
       [](v1::ControllerConfig* c) {
         c->mutable_mpc()->set_linearization(v1::LINEARIZATION_MODE_PAPER);
       }},
      {"ga",
       [](v1::ControllerConfig* c) {
         c->mutable_mpc()->set_solver(v1::SOLVER_KIND_GA);
         c->mutable_mpc()->set_horizon(8);
         c->mutable_mpc()->set_control_horizon(2);
       }},
      {"los_pid", [](v1::ControllerConfig* c) { c->set_kind(v1::CONTROLLER_KIND_LOS_PID); }},
      {"los_pid_ekf",
       [](v1::ControllerConfig* c) {
         c->set_kind(v1::CONTROLLER_KIND_LOS_PID);
         c->set_observer(v1::OBSERVER_KIND_EKF);
       }},
  };
}

v1::CreateSessionRequest Request(const Kind& kind) {
  v1::CreateSessionRequest r;
  v1::PathSpec* p = r.mutable_path();
  p->set_start_time_s(0);
  v1::LineSegment* l = p->add_segments()->mutable_line();
  l->set_length_m(3000);
  l->set_speed_mps(4);
  r.mutable_initial_pose()->set_y_m(10);
  r.set_start_time_s(0);
  kind.configure(r.mutable_config());
  return r;
}

// A session driving an RK4 plant from 10 m off a straight path.
class Driver {
 public:
  explicit Driver(std::unique_ptr<Session> s) : s_(std::move(s)) { x_ << 0, 10, 0, 0, 0, 0; }
  v1::StepRequest Next() const {
    v1::StepRequest r;
    r.set_seq(seq_);
    r.set_t_s((seq_ - 1) * 0.5);
    r.mutable_pose()->set_x_m(x_[0]);
    r.mutable_pose()->set_y_m(x_[1]);
    r.mutable_pose()->set_psi_rad(control::WrapToPi(x_[2]));
    return r;
  }
  void Step() {
    absl::StatusOr<v1::StepReply> reply = s_->Step(Next());
    ASSERT_TRUE(reply.ok()) << reply.status();
    x_ = control::Rk4Step(control::ShipParams{}, x_, ToVector(reply->applied()),
                          control::Vector2d::Zero(), control::Vector2d::Zero(), 0.5, 10);
    ++seq_;
    last_ = *reply;
  }
  Session& session() { return *s_; }
  const v1::StepReply& last() const { return last_; }

 private:
  std::unique_ptr<Session> s_;
  control::Vector6d x_;
  uint64_t seq_ = 1;
  v1::StepReply last_;
};

void ExpectSameReply(v1::StepReply a, v1::StepReply b, const std::string& where) {
  a.set_compute_time_us(0);
  b.set_compute_time_us(0);
  std::string diff;
  MessageDifferencer md;
  md.ReportDifferencesToString(&diff);
  EXPECT_TRUE(md.Compare(a, b)) << where << ": " << diff;
}

template <typename Message>
Message Read(const std::string& path) {
  Message m;
  std::ifstream f(path, std::ios::binary);
  EXPECT_TRUE(f.good()) << path;
  EXPECT_TRUE(m.ParseFromIstream(&f)) << path;
  return m;
}

// Stepped sessions of every kind, a few steps in.
std::vector<std::pair<std::string, std::unique_ptr<Driver>>> SteppedSessions() {
  std::vector<std::pair<std::string, std::unique_ptr<Driver>>> out;
  for (const Kind& kind : Kinds()) {
    absl::StatusOr<std::unique_ptr<Session>> s = Session::Create(Request(kind));
    EXPECT_TRUE(s.ok()) << kind.name << ": " << s.status();
    if (!s.ok()) continue;
    auto d = std::make_unique<Driver>(*std::move(s));
    for (int k = 0; k < 12; ++k) d->Step();
    out.emplace_back(kind.name, std::move(d));
  }
  return out;
}

TEST(SnapshotStateTest, EveryComponentRoundTripsExactly) {
  for (auto& [name, d] : SteppedSessions()) {
    const v1::SessionSnapshot snap = d->session().Snapshot();
    EXPECT_EQ(snap.format_version(), Session::kSnapshotFormatVersion) << name;
    EXPECT_TRUE(snap.controller_state().empty()) << name;
    const v1::ControllerState& st = snap.state();
    // Which components each kind holds.
    if (name.rfind("los_pid", 0) == 0) {
      ASSERT_TRUE(st.has_los_pid()) << name;
      EXPECT_TRUE(st.los_pid().has_gate()) << name;
      EXPECT_EQ(st.los_pid().observer().has_ekf(), name == "los_pid_ekf") << name;
      EXPECT_EQ(st.los_pid().observer().has_direct(), name == "los_pid") << name;
    } else {
      ASSERT_TRUE(st.has_mpc()) << name;
      const v1::MpcState& m = st.mpc();
      EXPECT_TRUE(m.has_gate()) << name;
      EXPECT_EQ(m.observer().has_ekf(), name.rfind("ltv_ekf", 0) == 0) << name;
      EXPECT_EQ(m.observer().ekf().measurement_variance_size(), name == "ltv_ekf" ? 3 : 0)
          << name;
      EXPECT_EQ(m.has_estimator(), name == "paper") << name;
      EXPECT_EQ(m.has_delay_compensated(), name == "ltv_direct" || name == "ga") << name;
      EXPECT_EQ(m.plan_size(), name == "ga" ? 16 : 40) << name;
    }
    // Through the wire format, as --state_dir and Export/Import carry it.
    v1::SessionSnapshot copy;
    ASSERT_TRUE(copy.ParseFromString(snap.SerializeAsString()));
    absl::StatusOr<std::unique_ptr<Session>> restored = Session::Restore(copy);
    ASSERT_TRUE(restored.ok()) << name << ": " << restored.status();
    // The restored state is the saved one, bit for bit.
    EXPECT_EQ((*restored)->Snapshot().SerializeAsString(), snap.SerializeAsString()) << name;
    // And the next steps are the same.
    for (int k = 0; k < 3; ++k) {
      absl::StatusOr<v1::StepReply> b = (*restored)->Step(d->Next());
      ASSERT_TRUE(b.ok()) << name << ": " << b.status();
      d->Step();
      ExpectSameReply(d->last(), *b, name);
    }
  }
}

// A malformed state is refused with InvalidArgument naming the field.
TEST(SnapshotStateTest, MalformedStateIsRefusedNamingTheField) {
  for (auto& [name, d] : SteppedSessions()) {
    const v1::SessionSnapshot good = d->session().Snapshot();
    ASSERT_TRUE(Session::Restore(good).ok()) << name;
    const bool mpc = good.state().has_mpc();
    auto refused = [&, name = name](const std::function<void(v1::SessionSnapshot&)>& edit,
                                    const std::string& field) {
      v1::SessionSnapshot bad = good;
      edit(bad);
      absl::StatusOr<std::unique_ptr<Session>> s = Session::Restore(bad);
      EXPECT_EQ(s.status().code(), absl::StatusCode::kInvalidArgument) << name << " " << field;
      EXPECT_NE(s.status().message().find(field), std::string::npos)
          << name << ": \"" << s.status().message() << "\" does not name " << field;
    };
    auto observer = [mpc](v1::SessionSnapshot& s) {
      return mpc ? s.mutable_state()->mutable_mpc()->mutable_observer()
                 : s.mutable_state()->mutable_los_pid()->mutable_observer();
    };
    auto gate = [mpc](v1::SessionSnapshot& s) {
      return mpc ? s.mutable_state()->mutable_mpc()->mutable_gate()
                 : s.mutable_state()->mutable_los_pid()->mutable_gate();
    };
    const std::string root = mpc ? "state.mpc" : "state.los_pid";
    refused([](v1::SessionSnapshot& s) { s.clear_state(); }, "state.mpc or state.los_pid");
    refused(
        [&](v1::SessionSnapshot& s) {
          mpc ? s.mutable_state()->mutable_mpc()->clear_observer()
              : s.mutable_state()->mutable_los_pid()->clear_observer();
        },
        root + ".observer");
    refused(
        [&](v1::SessionSnapshot& s) {
          mpc ? s.mutable_state()->mutable_mpc()->clear_gate()
              : s.mutable_state()->mutable_los_pid()->clear_gate();
        },
        root + ".gate is missing");
    refused([&](v1::SessionSnapshot& s) { gate(s)->mutable_p_fix()->RemoveLast(); },
            root + ".gate.p_fix: 2 values, expected 3");
    refused([&](v1::SessionSnapshot& s) { gate(s)->set_phase(7); }, root + ".gate.phase");
    refused([&](v1::SessionSnapshot& s) { gate(s)->clear_t_fix_s(); },
            root + ".gate.t_fix_s is missing");
    refused([&](v1::SessionSnapshot& s) { gate(s)->set_velocity(1, kNaN); },
            root + ".gate.velocity[1] is not finite");
    if (good.state().mpc().observer().has_ekf() || good.state().los_pid().observer().has_ekf()) {
      refused(
          [&](v1::SessionSnapshot& s) { observer(s)->mutable_ekf()->mutable_p()->RemoveLast(); },
          root + ".observer.ekf.p: 99 values, expected 100");
      refused([&](v1::SessionSnapshot& s) { observer(s)->mutable_ekf()->set_x(3, kNaN); },
              root + ".observer.ekf.x[3] is not finite");
      // The adaptive measurement-noise estimate (every EKF kind here has
      // ADAPTIVE noise; ltv_ekf_fixed has none).
      const bool adaptive =
          (mpc ? good.state().mpc().observer().ekf() : good.state().los_pid().observer().ekf())
              .measurement_variance_size() == 3;
      EXPECT_EQ(adaptive, name != "ltv_ekf_fixed") << name;
      if (adaptive) {
        refused(
            [&](v1::SessionSnapshot& s) {
              observer(s)->mutable_ekf()->mutable_measurement_variance()->RemoveLast();
            },
            root + ".observer.ekf.measurement_variance: 2 values, expected 3");
        refused(
            [&](v1::SessionSnapshot& s) {
              observer(s)->mutable_ekf()->set_measurement_variance(0, kNaN);
            },
            root + ".observer.ekf.measurement_variance[0] is not finite");
        refused(
            [&](v1::SessionSnapshot& s) {
              observer(s)->mutable_ekf()->set_measurement_variance(2, 1e9);
            },
            "ekf: restored measurement-noise estimate is outside its configured bounds");
        refused(
            [&](v1::SessionSnapshot& s) {
              observer(s)->mutable_ekf()->clear_measurement_variance();
            },
            "ekf: the snapshot has no measurement-noise estimate");
      } else {
        refused(
            [&](v1::SessionSnapshot& s) {
              observer(s)->mutable_ekf()->mutable_measurement_variance()->Resize(3, 1.0);
            },
            "ekf: the snapshot has a measurement-noise estimate");
      }
      // Another observer's state than the configuration's.
      refused(
          [&](v1::SessionSnapshot& s) {
            v1::DirectObserverState* o = observer(s)->mutable_direct();
            o->set_initialized(true);
            o->set_t_s(0);
            o->set_t_measured_s(0);
            o->mutable_last_measured()->Resize(3, 0.0);
            o->mutable_eta_dot()->Resize(3, 0.0);
            o->mutable_estimate()->Resize(6, 0.0);
          },
          "ekf: the snapshot holds another observer's state");
    } else {
      refused(
          [&](v1::SessionSnapshot& s) {
            observer(s)->mutable_direct()->mutable_estimate()->RemoveLast();
          },
          root + ".observer.direct.estimate: 5 values, expected 6");
      refused([&](v1::SessionSnapshot& s) { observer(s)->mutable_direct()->set_t_s(kNaN); },
              root + ".observer.direct.t_s is not finite");
      refused(
          [&](v1::SessionSnapshot& s) {
            v1::EkfState* o = observer(s)->mutable_ekf();
            o->set_initialized(true);
            o->set_t_s(0);
            o->mutable_x()->Resize(10, 0.0);
            o->mutable_p()->Resize(100, 0.0);
            o->mutable_innovation()->Resize(3, 0.0);
          },
          "direct observer: the snapshot holds another observer's state");
    }
    if (mpc) {
      refused([](v1::SessionSnapshot& s) { s.mutable_state()->mutable_mpc()->add_plan(0); },
              "state.mpc.plan: ");
      refused(
          [](v1::SessionSnapshot& s) {
            s.mutable_state()->mutable_mpc()->add_plan(0);
            s.mutable_state()->mutable_mpc()->add_plan(0);
          },
          "plan has");
      refused([](v1::SessionSnapshot& s) { s.mutable_state()->mutable_mpc()->set_plan(5, kNaN); },
              "state.mpc.plan[5] is not finite");
      refused([](v1::SessionSnapshot& s) { s.mutable_state()->mutable_mpc()->clear_u_prev(); },
              "state.mpc.u_prev: 0 values, expected 2");
      const v1::MpcState& m = good.state().mpc();
      if (m.has_estimator()) {
        refused([](v1::SessionSnapshot& s) { s.mutable_state()->mutable_mpc()->clear_estimator(); },
                "no disturbance estimator state");
        refused(
            [](v1::SessionSnapshot& s) {
              s.mutable_state()->mutable_mpc()->mutable_estimator()->mutable_raw()->Add(0);
            },
            "state.mpc.estimator.raw: 3 values, expected 2");
      } else {
        refused(
            [](v1::SessionSnapshot& s) {
              *s.mutable_state()->mutable_mpc()->mutable_estimator() =
                  v1::DisturbanceEstimatorState();
            },
            "state.mpc.estimator.estimate: 0 values");
      }
      if (m.has_delay_compensated()) {
        refused(
            [](v1::SessionSnapshot& s) {
              s.mutable_state()->mutable_mpc()->clear_delay_compensated();
            },
            "no delay-compensated estimator state");
        refused(
            [](v1::SessionSnapshot& s) {
              s.mutable_state()->mutable_mpc()->mutable_delay_compensated()->set_gap_s(-1);
            },
            "estimator: restored gap");
      }
      // The controller of another kind.
      refused([](v1::SessionSnapshot& s) { s.mutable_state()->mutable_los_pid()->set_t_s(1); },
              "state.los_pid.started is missing");
    } else {
      refused(
          [](v1::SessionSnapshot& s) {
            s.mutable_state()->mutable_los_pid()->set_heading_integral(kNaN);
          },
          "state.los_pid.heading_integral is not finite");
      refused(
          [](v1::SessionSnapshot& s) {
            s.mutable_state()->mutable_los_pid()->set_heading_integral(1e30);
          },
          "los_pid: restored integrals are outside the bounds");
    }
    // A positional state in format 3.
    refused([](v1::SessionSnapshot& s) { s.add_controller_state(0); }, "positional");
  }
}

// Format 2 (the positional controller_state) is still read: the snapshots
// in tests/data were written by the code before the typed state, from a
// session 12 steps in, with the next request and the reply the original
// gave to it (compute_time_us zeroed).
// A session keeps its heading reference across a restore: a snapshot written
// before mpc.drift_angle_reference existed (its effective configuration has
// no such field) runs on with the path tangent; a new one carries the field.
TEST(SnapshotStateTest, ASnapshotWithoutTheDriftAngleFieldKeepsThePathTangent) {
  v1::CreateSessionRequest create;
  v1::ArcSegment* arc = create.mutable_path()->add_segments()->mutable_arc();
  arc->set_radius_m(200);
  arc->set_turn_angle_rad(3);
  arc->set_speed_mps(4);
  absl::StatusOr<std::unique_ptr<Session>> s = Session::Create(create);
  ASSERT_TRUE(s.ok()) << s.status();
  v1::SessionSnapshot snap = (*s)->Snapshot();
  ASSERT_TRUE(snap.create_request().config().mpc().has_drift_angle_reference());
  EXPECT_TRUE(snap.create_request().config().mpc().drift_angle_reference());
  absl::StatusOr<std::unique_ptr<Session>> same = Session::Restore(snap);
  ASSERT_TRUE(same.ok()) << same.status();
  EXPECT_TRUE((*same)->effective_config().mpc().drift_angle_reference());
  snap.mutable_create_request()->mutable_config()->mutable_mpc()->clear_drift_angle_reference();
  absl::StatusOr<std::unique_ptr<Session>> old = Session::Restore(snap);
  ASSERT_TRUE(old.ok()) << old.status();
  EXPECT_FALSE((*old)->effective_config().mpc().drift_angle_reference());
}

// The same for the two defaults that came to be sized by the hull: a
// snapshot without them (written before) keeps the fixed values it ran with,
// 0.6 m/s and 2 s, not the ones its hull would now derive; a new one carries
// its own. On a 2 m boat the derived ones are 0.096 m/s and 0.50 s.
TEST(SnapshotStateTest, ASnapshotWithoutTheHullSizedFadeAndSlopeKeepsTheFixedOnes) {
  v1::CreateSessionRequest create;
  v1::ArcSegment* arc = create.mutable_path()->add_segments()->mutable_arc();
  arc->set_radius_m(10);
  arc->set_turn_angle_rad(3);
  arc->set_speed_mps(1);
  v1::ShipParameters* ship = create.mutable_config()->mutable_ship();
  ship->set_m11_kg(88);
  ship->set_m22_kg(120);
  ship->set_m33_kgm2(30);
  ship->set_d11_kgps(50);
  ship->set_d22_kgps(100);
  ship->set_d33_kgm2ps(15);
  v1::InputBounds* bounds = create.mutable_config()->mutable_bounds();
  bounds->mutable_min()->set_surge_n(-100);
  bounds->mutable_min()->set_yaw_nm(-20);
  bounds->mutable_max()->set_surge_n(100);
  bounds->mutable_max()->set_yaw_nm(20);
  absl::StatusOr<std::unique_ptr<Session>> s = Session::Create(create);
  ASSERT_TRUE(s.ok()) << s.status();
  v1::SessionSnapshot snap = (*s)->Snapshot();
  const double fade = snap.create_request().config().mpc().course_fade_speed_mps();
  const double slope = snap.create_request().config().estimator().slope_time_constant_s();
  EXPECT_NEAR(fade, 0.0956, 1e-4);
  EXPECT_NEAR(slope, 0.504, 1e-3);
  absl::StatusOr<std::unique_ptr<Session>> same = Session::Restore(snap);
  ASSERT_TRUE(same.ok()) << same.status();
  EXPECT_EQ((*same)->effective_config().mpc().course_fade_speed_mps(), fade);
  EXPECT_EQ((*same)->effective_config().estimator().slope_time_constant_s(), slope);
  snap.mutable_create_request()->mutable_config()->mutable_mpc()->clear_course_fade_speed_mps();
  snap.mutable_create_request()
      ->mutable_config()
      ->mutable_estimator()
      ->clear_slope_time_constant_s();
  absl::StatusOr<std::unique_ptr<Session>> old = Session::Restore(snap);
  ASSERT_TRUE(old.ok()) << old.status();
  EXPECT_EQ((*old)->effective_config().mpc().course_fade_speed_mps(), 0.6);
  EXPECT_EQ((*old)->effective_config().estimator().slope_time_constant_s(), 2.0);
}

TEST(SnapshotStateTest, Format2SnapshotsRestoreAndGiveTheOriginalsNextReply) {
  for (const std::string kind : {"ltv_direct", "ltv_ekf", "paper", "los_pid"}) {
    const std::string base = std::string(SHIPCTL_SOURCE_DIR) + "/tests/data/snapshot_v2_" + kind;
    const auto snap = Read<v1::SessionSnapshot>(base + ".pb");
    const auto request = Read<v1::StepRequest>(base + ".next_request.pb");
    const auto reply = Read<v1::StepReply>(base + ".next_reply.pb");
    ASSERT_EQ(snap.format_version(), Session::kSnapshotFormatVersionPositional) << kind;
    ASSERT_FALSE(snap.controller_state().empty()) << kind;
    absl::StatusOr<std::unique_ptr<Session>> s = Session::Restore(snap);
    ASSERT_TRUE(s.ok()) << kind << ": " << s.status();
    // Re-saved in format 3, it restores to the same state.
    const v1::SessionSnapshot v3 = (*s)->Snapshot();
    EXPECT_EQ(v3.format_version(), Session::kSnapshotFormatVersion);
    absl::StatusOr<std::unique_ptr<Session>> s3 = Session::Restore(v3);
    ASSERT_TRUE(s3.ok()) << kind << ": " << s3.status();
    absl::StatusOr<v1::StepReply> got = (*s)->Step(request);
    ASSERT_TRUE(got.ok()) << kind << ": " << got.status();
    absl::StatusOr<v1::StepReply> got3 = (*s3)->Step(request);
    ASSERT_TRUE(got3.ok()) << kind << ": " << got3.status();
    // The replies were recorded before StepReply.observer_noise: the EKF's
    // is the configured noise (a format-2 snapshot's EKF fixes it).
    if (kind == "ltv_ekf") {
      EXPECT_EQ(got->observer_noise().position_sigma_x_m(),
                (*s)->effective_config().ekf().position_sigma_m());
      EXPECT_EQ((*s)->effective_config().ekf().measurement_noise(),
                v1::MEASUREMENT_NOISE_MODE_FIXED);
    }
    got->clear_observer_noise();
    got3->clear_observer_noise();
    ExpectSameReply(*got, reply, kind + " from format 2");
    ExpectSameReply(*got3, reply, kind + " from format 2 re-saved as 3");
    // A corrupt format-2 state is still refused.
    v1::SessionSnapshot bad = snap;
    bad.mutable_controller_state()->RemoveLast();
    EXPECT_EQ(Session::Restore(bad).status().code(), absl::StatusCode::kInvalidArgument) << kind;
  }
}

}  // namespace
}  // namespace shipctl
