// Wrote tests/data/snapshot_v2_*.pb at commit 419a63c (format 2, the positional
// controller_state), built as a tests/*_test.cc. Kept for provenance only: it is
// not built (format 2 is no longer written).
// snapshot_v2_ltv_direct.next_reply.pb was re-recorded (from the restored
// snapshot, by the current code) when the delay-compensated estimator's
// finite-difference steps became sized by the vessel: the reply moved by about
// 1e-11 relative; the snapshot itself is the original.
#include <fstream>
#include <memory>
#include <string>

#include <gtest/gtest.h>

#include "control/angles.h"
#include "control/discretization.h"
#include "session/session.h"

namespace shipctl {
namespace {

void Write(const std::string& path, const google::protobuf::Message& m) {
  std::ofstream f(path, std::ios::binary);
  ASSERT_TRUE(m.SerializeToOstream(&f));
}

TEST(WriteV2, All) {
  const std::string dir = std::string(SHIPCTL_SOURCE_DIR) + "/tests/data/";
  for (const std::string kind : {"ltv_direct", "ltv_ekf", "paper", "los_pid"}) {
    v1::CreateSessionRequest r;
    v1::PathSpec* p = r.mutable_path();
    p->set_start_time_s(0);
    v1::LineSegment* l = p->add_segments()->mutable_line();
    l->set_length_m(3000);
    l->set_speed_mps(4);
    r.mutable_initial_pose()->set_y_m(10);
    r.set_start_time_s(0);
    r.set_label("fixture " + kind);
    if (kind == "ltv_ekf") r.mutable_config()->set_observer(v1::OBSERVER_KIND_EKF);
    if (kind == "paper") r.mutable_config()->mutable_mpc()->set_linearization(v1::LINEARIZATION_MODE_PAPER);
    if (kind == "los_pid") r.mutable_config()->set_kind(v1::CONTROLLER_KIND_LOS_PID);
    auto s = Session::Create(r);
    ASSERT_TRUE(s.ok()) << s.status();
    control::Vector6d x;
    x << 0, 10, 0, 0, 0, 0;
    uint64_t seq = 1;
    auto next = [&] {
      v1::StepRequest q;
      q.set_seq(seq);
      q.set_t_s((seq - 1) * 0.5);
      q.mutable_pose()->set_x_m(x[0]);
      q.mutable_pose()->set_y_m(x[1]);
      q.mutable_pose()->set_psi_rad(control::WrapToPi(x[2]));
      return q;
    };
    for (int k = 0; k < 12; ++k) {
      auto reply = (*s)->Step(next());
      ASSERT_TRUE(reply.ok()) << reply.status();
      control::Vector2d tau(reply->applied().surge_n(), reply->applied().yaw_nm());
      x = control::Rk4Step(control::ShipParams{}, x, tau, control::Vector2d::Zero(),
                           control::Vector2d::Zero(), 0.5, 10);
      ++seq;
    }
    v1::SessionSnapshot snap = (*s)->Snapshot();
    ASSERT_EQ(snap.format_version(), 2u);
    v1::StepRequest q = next();
    auto reply = (*s)->Step(q);
    ASSERT_TRUE(reply.ok());
    v1::StepReply rep = *reply;
    rep.set_compute_time_us(0);
    Write(dir + "snapshot_v2_" + kind + ".pb", snap);
    Write(dir + "snapshot_v2_" + kind + ".next_request.pb", q);
    Write(dir + "snapshot_v2_" + kind + ".next_reply.pb", rep);
  }
}

}  // namespace
}  // namespace shipctl
