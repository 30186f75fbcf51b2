// A controller session at the protobuf level: sequence numbers and retries,
// time checks, rejected requests that change nothing (compared with an
// untouched twin session), validated updates, and preview-only sessions.
#include "session/session.h"

#include <cmath>
#include <limits>
#include <memory>
#include <string>

#include "config/config_convert.h"
#include "control/angles.h"
#include "control/discretization.h"
#include "google/protobuf/util/message_differencer.h"
#include <gtest/gtest.h>

namespace shipctl {
namespace {

using control::Vector2d;
using control::Vector3d;
using control::Vector6d;
using google::protobuf::util::MessageDifferencer;

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

v1::CreateSessionRequest Request(bool with_path = true) {
  v1::CreateSessionRequest r;
  if (with_path) {
    v1::PathSpec* p = r.mutable_path();
    p->set_start_time_s(0);
    v1::LineSegment* l = p->add_segments()->mutable_line();
    l->set_length_m(3000);
    l->set_speed_mps(4);
  }
  r.mutable_initial_pose()->set_y_m(10);
  r.set_start_time_s(0);
  r.set_label("test");
  return r;
}

std::unique_ptr<Session> Make(const v1::CreateSessionRequest& r) {
  absl::StatusOr<std::unique_ptr<Session>> s = Session::Create(r);
  EXPECT_TRUE(s.ok()) << s.status();
  return s.ok() ? std::move(*s) : nullptr;
}

// Replies compared without the wall-clock compute time.
void ExpectSameReply(v1::StepReply a, v1::StepReply b, const std::string& where) {
  a.set_compute_time_us(0);
  b.set_compute_time_us(0);
  std::string diff;
  MessageDifferencer md;
  md.ReportDifferencesToString(&diff);
  EXPECT_TRUE(md.Compare(a, b)) << where << ": " << diff;
}

// A session driving an RK4 plant from 10 m off a straight path.
class Driver {
 public:
  explicit Driver(std::unique_ptr<Session> s) : s_(std::move(s)) { x_ << 0, 10, 0, 0, 0, 0; }

  v1::StepRequest Next() const {
    v1::StepRequest r;
    r.set_seq(seq_);
    r.set_t_s((seq_ - 1) * 0.5);  // seq 1 at t = 0
    r.mutable_pose()->set_x_m(x_[0]);
    r.mutable_pose()->set_y_m(x_[1]);
    r.mutable_pose()->set_psi_rad(control::WrapToPi(x_[2]));
    return r;
  }
  absl::StatusOr<v1::StepReply> Step(const v1::StepRequest& r) {
    absl::StatusOr<v1::StepReply> reply = s_->Step(r);
    if (reply.ok()) {
      const Vector2d tau = ToVector(reply->applied());
      x_ = control::Rk4Step(control::ShipParams{}, x_, tau, Vector2d::Zero(), Vector2d::Zero(), 0.5,
                            10);
      ++seq_;
      last_ = *reply;
    }
    return reply;
  }
  absl::StatusOr<v1::StepReply> Step() { return Step(Next()); }

  Session& session() { return *s_; }
  const v1::StepReply& last() const { return last_; }
  const Vector6d& x() const { return x_; }
  uint64_t seq() const { return seq_; }

 private:
  std::unique_ptr<Session> s_;
  Vector6d x_;
  uint64_t seq_ = 1;
  v1::StepReply last_;
};

TEST(SessionTest, CreateValidatesAndReturnsTheEffectiveConfig) {
  auto s = Make(Request());
  ASSERT_NE(s, nullptr);
  EXPECT_EQ(s->effective_config().mpc().horizon(), 20u);
  EXPECT_EQ(s->create_request().label(), "test");
  EXPECT_FALSE(s->has_stepped());
  EXPECT_EQ(s->steps(), 0u);

  v1::CreateSessionRequest bad = Request();
  bad.mutable_config()->mutable_mpc()->set_horizon(500);
  EXPECT_EQ(Session::Create(bad).status().code(), absl::StatusCode::kInvalidArgument);
  bad = Request();
  bad.mutable_initial_pose()->set_x_m(kNaN);
  EXPECT_EQ(Session::Create(bad).status().code(), absl::StatusCode::kInvalidArgument);
  bad = Request();
  bad.set_start_time_s(std::numeric_limits<double>::infinity());
  EXPECT_EQ(Session::Create(bad).status().code(), absl::StatusCode::kInvalidArgument);
  bad = Request();
  bad.mutable_path()->mutable_segments(0)->mutable_line()->set_speed_mps(0);
  EXPECT_EQ(Session::Create(bad).status().code(), absl::StatusCode::kInvalidArgument);
}

TEST(SessionTest, RetryOfTheLastSeqReturnsTheCachedReply) {
  Driver a(Make(Request())), b(Make(Request()));
  for (int k = 0; k < 9; ++k) {
    ASSERT_TRUE(a.Step().ok());
    ASSERT_TRUE(b.Step().ok());
  }
  const v1::StepRequest last_request = a.Next();
  ASSERT_TRUE(a.Step(last_request).ok());
  ASSERT_TRUE(b.Step().ok());
  const v1::StepReply last = a.last();
  const uint64_t steps = a.session().steps();
  // A retry of seq with the same content: the cached reply, verbatim. With a
  // different content: FAILED_PRECONDITION, nothing changed
  // (tests/step_retry_test.cc).
  v1::StepRequest retry = last_request;
  for (int i = 0; i < 2; ++i) {
    absl::StatusOr<v1::StepReply> r = a.session().Step(retry);
    ASSERT_TRUE(r.ok()) << r.status();
    EXPECT_TRUE(MessageDifferencer::Equals(*r, last)) << r->ShortDebugString();
  }
  retry.mutable_pose()->set_x_m(1e6);
  EXPECT_EQ(a.session().Step(retry).status().code(), absl::StatusCode::kFailedPrecondition);
  EXPECT_EQ(a.session().steps(), steps);
  EXPECT_EQ(a.session().last_seq(), a.seq() - 1);
  ASSERT_TRUE(a.Step().ok());
  ASSERT_TRUE(b.Step().ok());
  ExpectSameReply(a.last(), b.last(), "after retries");
}

TEST(SessionTest, RejectedStepsChangeNothing) {
  Driver a(Make(Request())), b(Make(Request()));
  for (int k = 0; k < 10; ++k) {
    ASSERT_TRUE(a.Step().ok());
    ASSERT_TRUE(b.Step().ok());
  }
  const uint64_t last_seq = a.session().last_seq();
  const double last_t = a.session().last_t_s();

  struct Bad {
    std::string what;
    v1::StepRequest req;
    absl::StatusCode code;
  };
  std::vector<Bad> bad;
  v1::StepRequest r = a.Next();
  r.set_seq(last_seq - 3);
  bad.push_back({"older seq", r, absl::StatusCode::kFailedPrecondition});
  r = a.Next();
  r.set_t_s(last_t);
  bad.push_back({"same t", r, absl::StatusCode::kInvalidArgument});
  r = a.Next();
  r.set_t_s(last_t - 1.0);
  bad.push_back({"t going backwards", r, absl::StatusCode::kInvalidArgument});
  r = a.Next();
  r.set_t_s(kNaN);
  bad.push_back({"NaN t", r, absl::StatusCode::kInvalidArgument});
  r = a.Next();
  r.mutable_pose()->set_y_m(kNaN);
  bad.push_back({"NaN pose", r, absl::StatusCode::kInvalidArgument});
  r = a.Next();
  r.mutable_pose()->set_psi_rad(-std::numeric_limits<double>::infinity());
  bad.push_back({"Inf heading", r, absl::StatusCode::kInvalidArgument});
  r = a.Next();
  for (int i = 0; i < 19; ++i) r.add_reference_preview()->set_x_m(i);
  bad.push_back({"preview of 19", r, absl::StatusCode::kInvalidArgument});
  r = a.Next();
  for (int i = 0; i < 21; ++i) r.add_reference_preview()->set_x_m(i);
  bad.push_back({"preview of 21", r, absl::StatusCode::kInvalidArgument});
  r = a.Next();
  for (int i = 0; i < 20; ++i) r.add_reference_preview()->set_x_m(i);
  r.mutable_reference_preview(4)->set_psi_rad(kNaN);
  bad.push_back({"NaN in preview", r, absl::StatusCode::kInvalidArgument});

  for (const Bad& x : bad) {
    absl::StatusOr<v1::StepReply> reply = a.session().Step(x.req);
    EXPECT_EQ(reply.status().code(), x.code) << x.what << ": " << reply.status();
    EXPECT_EQ(a.session().last_seq(), last_seq) << x.what;
    EXPECT_EQ(a.session().last_t_s(), last_t) << x.what;
    EXPECT_EQ(a.session().steps(), 10u) << x.what;
  }
  for (int k = 0; k < 5; ++k) {
    ASSERT_TRUE(a.Step().ok());
    ASSERT_TRUE(b.Step().ok());
    ExpectSameReply(a.last(), b.last(), "after rejected steps " + std::to_string(k));
  }
}

TEST(SessionTest, TimeBeforeTheStartIsRejected) {
  v1::CreateSessionRequest req = Request();
  req.set_start_time_s(10.0);
  auto s = Make(req);
  v1::StepRequest r;
  r.set_seq(1);
  r.set_t_s(9.5);
  r.mutable_pose()->set_y_m(10);
  absl::StatusOr<v1::StepReply> reply = s->Step(r);
  EXPECT_EQ(reply.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_FALSE(s->has_stepped());
  r.set_t_s(10.0);
  reply = s->Step(r);
  ASSERT_TRUE(reply.ok()) << reply.status();
  EXPECT_EQ(reply->seq(), 1u);
  EXPECT_TRUE(s->has_stepped());
  EXPECT_EQ(s->last_t_s(), 10.0);
}

TEST(SessionTest, ReplyCarriesTheStep) {
  Driver d(Make(Request()));
  v1::StepRequest r = d.Next();
  r.set_session_id("abc");
  r.set_want_prediction(true);
  absl::StatusOr<v1::StepReply> reply = d.Step(r);
  ASSERT_TRUE(reply.ok()) << reply.status();
  EXPECT_EQ(reply->session_id(), "abc");
  EXPECT_EQ(reply->seq(), r.seq());
  EXPECT_EQ(reply->predicted_size(), 20);
  EXPECT_EQ(reply->solver_status(), v1::SOLVER_STATUS_OPTIMAL);
  EXPECT_FALSE(reply->fallback());
  EXPECT_EQ(reply->reference().x_m(), 0.0);
  EXPECT_LE(std::abs(reply->applied().surge_n()), 2e5);
  EXPECT_LE(std::abs(reply->applied().yaw_nm()), 3e5);
  ASSERT_TRUE(d.Step().ok());
  EXPECT_EQ(d.last().predicted_size(), 0);
  EXPECT_EQ(d.session().steps(), 2u);
}

// The EKF's noise figures in every reply: with no sigma given the estimate
// starts at 1 m / 0.5 deg and falls to near its floor (1 mm, 0.01 deg) on
// the Driver's exact poses; given sigmas are reported as they are; the direct
// observer reports none.
TEST(SessionTest, ReplyCarriesTheEkfsNoiseFigures) {
  v1::CreateSessionRequest adaptive = Request();
  adaptive.mutable_config()->set_observer(v1::OBSERVER_KIND_EKF);
  Driver d(Make(adaptive));
  ASSERT_TRUE(d.Step().ok());
  EXPECT_TRUE(d.last().has_observer_noise());
  EXPECT_EQ(d.last().observer_noise().position_sigma_x_m(), 1.0);
  EXPECT_NEAR(d.last().observer_noise().heading_sigma_deg(), 0.5, 1e-12);
  EXPECT_GT(d.last().observer_noise().d_hat_sigma().yaw_nm(), 0.0);
  for (int k = 0; k < 600; ++k) ASSERT_TRUE(d.Step().ok());  // 5 min
  const v1::ObserverNoise& n = d.last().observer_noise();
  // At the floor, or within a few mm of it (what is left is model
  // mismatch: the Driver's plant integrates more finely than the filter).
  EXPECT_GE(n.position_sigma_x_m(), 1e-3 - 1e-12);
  EXPECT_LT(n.position_sigma_x_m(), 5e-3);
  EXPECT_GE(n.position_sigma_y_m(), 1e-3 - 1e-12);
  EXPECT_LT(n.position_sigma_y_m(), 5e-3);
  EXPECT_GE(n.heading_sigma_deg(), 0.01 - 1e-12);
  EXPECT_LT(n.heading_sigma_deg(), 0.05);
  EXPECT_GT(n.d_hat_sigma().surge_n(), 0.0);
  EXPECT_GT(n.d_hat_sigma().yaw_nm(), 0.0);

  v1::CreateSessionRequest fixed = adaptive;
  fixed.mutable_config()->mutable_ekf()->set_position_sigma_m(0.7);
  Driver f(Make(fixed));
  for (int k = 0; k < 20; ++k) ASSERT_TRUE(f.Step().ok());
  EXPECT_EQ(f.last().observer_noise().position_sigma_x_m(), 0.7);
  EXPECT_NEAR(f.last().observer_noise().heading_sigma_deg(), 0.5, 1e-12);

  Driver direct(Make(Request()));
  ASSERT_TRUE(direct.Step().ok());
  EXPECT_FALSE(direct.last().has_observer_noise());
}

TEST(SessionTest, SeqMayJumpForward) {
  Driver d(Make(Request()));
  ASSERT_TRUE(d.Step().ok());
  v1::StepRequest r = d.Next();
  r.set_seq(100);
  ASSERT_TRUE(d.session().Step(r).ok());
  EXPECT_EQ(d.session().last_seq(), 100u);
  r.set_seq(99);
  r.set_t_s(r.t_s() + 0.5);
  EXPECT_EQ(d.session().Step(r).status().code(), absl::StatusCode::kFailedPrecondition);
}

v1::UpdateSessionRequest WeightsUpdate(double qx, double qy, double qpsi) {
  v1::UpdateSessionRequest u;
  u.set_update_weights(true);
  u.mutable_mpc()->mutable_q()->set_x(qx);
  u.mutable_mpc()->mutable_q()->set_y(qy);
  u.mutable_mpc()->mutable_q()->set_psi(qpsi);
  return u;
}

TEST(SessionTest, BadUpdatesAreRejectedAndChangeNothing) {
  Driver a(Make(Request())), b(Make(Request()));
  for (int k = 0; k < 10; ++k) {
    ASSERT_TRUE(a.Step().ok());
    ASSERT_TRUE(b.Step().ok());
  }
  const v1::CreateSessionRequest before = a.session().create_request();
  std::vector<std::pair<std::string, v1::UpdateSessionRequest>> bad;
  bad.push_back({"nothing to update", v1::UpdateSessionRequest()});
  bad.push_back({"negative q", WeightsUpdate(-1, 1, 1)});
  bad.push_back({"zero Q", WeightsUpdate(0, 0, 0)});
  v1::UpdateSessionRequest u = WeightsUpdate(1, 1, 1);
  u.mutable_mpc()->mutable_r()->set_surge(-0.1);
  u.mutable_mpc()->mutable_r()->set_yaw(0.1);
  bad.push_back({"negative r", u});
  u = WeightsUpdate(1, 1, 1);
  u.mutable_mpc()->set_reference_gain(1.0);
  bad.push_back({"K' = 1", u});
  u = WeightsUpdate(1, 1, 1);
  u.mutable_mpc()->set_horizon(10);
  bad.push_back({"horizon change", u});
  u = WeightsUpdate(1, 1, 1);
  u.mutable_mpc()->set_linearization(v1::LINEARIZATION_MODE_PAPER);
  bad.push_back({"mode change", u});
  u = WeightsUpdate(1, 1, 1);
  u.mutable_mpc()->set_course_fade_speed_mps(1.0);
  bad.push_back({"course fade change", u});
  u = WeightsUpdate(1, 1, 1);
  u.mutable_mpc()->mutable_rate_max()->set_surge_n(kNaN);
  bad.push_back({"NaN rate", u});
  u = {};
  u.set_update_bounds(true);
  u.mutable_bounds()->mutable_min()->set_surge_n(1e5);
  u.mutable_bounds()->mutable_max()->set_surge_n(-1e5);
  bad.push_back({"min > max", u});
  u = {};
  u.set_update_path(true);
  bad.push_back({"empty path", u});
  u = {};
  u.set_update_path(true);
  u.mutable_path()->add_segments()->mutable_line()->set_length_m(-5);
  bad.push_back({"bad path", u});
  // A valid part does not get applied when another part is invalid.
  u = WeightsUpdate(5, 5, 5);
  u.set_update_bounds(true);
  u.mutable_bounds()->mutable_min()->set_yaw_nm(kNaN);
  bad.push_back({"good weights, bad bounds", u});
  u = WeightsUpdate(5, 5, 5);
  u.set_update_path(true);
  u.mutable_path()->add_segments()->mutable_arc()->set_radius_m(0);
  bad.push_back({"good weights, bad path", u});

  for (const auto& [what, upd] : bad) {
    const absl::Status s = a.session().Update(upd);
    EXPECT_EQ(s.code(), absl::StatusCode::kInvalidArgument) << what << ": " << s;
    std::string diff;
    MessageDifferencer md;
    md.ReportDifferencesToString(&diff);
    EXPECT_TRUE(md.Compare(a.session().create_request(), before)) << what << ": " << diff;
  }
  for (int k = 0; k < 5; ++k) {
    ASSERT_TRUE(a.Step().ok());
    ASSERT_TRUE(b.Step().ok());
    ExpectSameReply(a.last(), b.last(), "after rejected updates " + std::to_string(k));
  }
}

TEST(SessionTest, ValidUpdatesTakeEffect) {
  Driver d(Make(Request()));
  for (int k = 0; k < 10; ++k) ASSERT_TRUE(d.Step().ok());
  ASSERT_TRUE(d.session().Update(WeightsUpdate(2, 3, 50)).ok());
  EXPECT_EQ(d.session().effective_config().mpc().q().y(), 3.0);
  EXPECT_EQ(d.session().effective_config().mpc().r().surge(), 0.001);  // untouched

  v1::UpdateSessionRequest u;
  u.set_update_bounds(true);
  u.mutable_bounds()->mutable_min()->set_surge_n(-5e4);
  u.mutable_bounds()->mutable_min()->set_yaw_nm(-5e4);
  u.mutable_bounds()->mutable_max()->set_surge_n(5e4);
  u.mutable_bounds()->mutable_max()->set_yaw_nm(5e4);
  ASSERT_TRUE(d.session().Update(u).ok());
  EXPECT_EQ(d.session().effective_config().bounds().max().surge_n(), 5e4);
  for (int k = 0; k < 5; ++k) {
    ASSERT_TRUE(d.Step().ok());
    EXPECT_LE(std::abs(d.last().applied().surge_n()), 5e4);
    EXPECT_LE(std::abs(d.last().applied().yaw_nm()), 5e4);
  }

  // A new path: a line 100 m to the east, the reference jumps there.
  u = {};
  u.set_update_path(true);
  v1::PathSpec* p = u.mutable_path();
  p->mutable_start()->set_y_m(100);
  p->add_segments()->mutable_line()->set_length_m(3000);
  p->mutable_segments(0)->mutable_line()->set_speed_mps(4);
  ASSERT_TRUE(d.session().Update(u).ok());
  EXPECT_EQ(d.session().create_request().path().start().y_m(), 100.0);
  ASSERT_TRUE(d.Step().ok());
  EXPECT_EQ(d.last().reference().y_m(), 100.0);
}

// An update of weights that leaves rate_max out keeps the session's rate
// bounds (UpdateSessionRequest: "Present fields replace the session's").
TEST(SessionTest, WeightsUpdateWithoutRateMaxKeepsTheRateBounds) {
  v1::CreateSessionRequest req = Request();
  req.mutable_config()->mutable_mpc()->mutable_rate_max()->set_surge_n(1e4);
  req.mutable_config()->mutable_mpc()->mutable_rate_max()->set_yaw_nm(2e4);
  auto s = Make(req);
  ASSERT_TRUE(s->Update(WeightsUpdate(2, 2, 50)).ok());
  EXPECT_EQ(s->effective_config().mpc().rate_max().surge_n(), 1e4);
  EXPECT_EQ(s->effective_config().mpc().rate_max().yaw_nm(), 2e4);
  // A present rate_max replaces them, also by zeros (= none).
  v1::UpdateSessionRequest u = WeightsUpdate(2, 2, 50);
  u.mutable_mpc()->mutable_rate_max();
  ASSERT_TRUE(s->Update(u).ok());
  EXPECT_EQ(s->effective_config().mpc().rate_max().surge_n(), 0.0);
  EXPECT_EQ(s->effective_config().mpc().rate_max().yaw_nm(), 0.0);
}

// Same for the reference gain K' (optional: set means replace, even by 0).
TEST(SessionTest, WeightsUpdateWithoutReferenceGainKeepsIt) {
  v1::CreateSessionRequest req = Request();
  req.mutable_config()->mutable_mpc()->set_reference_gain(0.5);
  auto s = Make(req);
  ASSERT_TRUE(s->Update(WeightsUpdate(2, 2, 50)).ok());
  EXPECT_EQ(s->effective_config().mpc().reference_gain(), 0.5);
  v1::UpdateSessionRequest u = WeightsUpdate(2, 2, 50);
  u.mutable_mpc()->set_reference_gain(0.0);
  ASSERT_TRUE(s->Update(u).ok());
  EXPECT_EQ(s->effective_config().mpc().reference_gain(), 0.0);
  // terminal_weight: 0 = not given, kept.
  EXPECT_EQ(s->effective_config().mpc().terminal_weight(), 1.0);
}

TEST(SessionTest, PreviewOnlySessionWorksWithPreviews) {
  auto s = Make(Request(/*with_path=*/false));
  ASSERT_NE(s, nullptr);
  Driver d(std::move(s));
  // Without a path a step needs a preview.
  v1::StepRequest r = d.Next();
  EXPECT_EQ(d.session().Step(r).status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_FALSE(d.session().has_stepped());
  // With N previews along the +x line at 4 m/s it steers onto the line.
  for (int k = 0; k < 300; ++k) {
    r = d.Next();
    for (int i = 1; i <= 20; ++i) {
      v1::Pose* p = r.add_reference_preview();
      p->set_x_m(4.0 * (r.t_s() + 0.5 * i));
    }
    absl::StatusOr<v1::StepReply> reply = d.Step(r);
    ASSERT_TRUE(reply.ok()) << "step " << k << ": " << reply.status();
    EXPECT_LE(std::abs(reply->applied().surge_n()), 2e5);
    EXPECT_LE(std::abs(reply->applied().yaw_nm()), 3e5);
  }
  EXPECT_LT(std::abs(d.x()[1]), 0.5);
  EXPECT_NEAR(d.x()[0], 4.0 * 150, 2.0);
  // Updating a preview-only session to a path works; afterwards no preview needed.
  v1::UpdateSessionRequest u;
  u.set_update_path(true);
  *u.mutable_path() = Request().path();
  ASSERT_TRUE(d.session().Update(u).ok());
  ASSERT_TRUE(d.Step().ok());
}

// LOS+PID runs from previews as the MPC does: a session without a path is
// created, each step needs a preview of exactly N = mpc.horizon poses, and
// with them it steers onto the line (the same figures as with the path).
TEST(SessionTest, LosPidPreviewOnlySessionWorksWithPreviews) {
  v1::CreateSessionRequest req = Request(/*with_path=*/false);
  req.mutable_config()->set_kind(v1::CONTROLLER_KIND_LOS_PID);
  absl::StatusOr<std::unique_ptr<Session>> created = Session::Create(req);
  ASSERT_TRUE(created.ok()) << created.status();
  Driver d(std::move(*created));
  const auto preview = [](v1::StepRequest* r, int n) {
    for (int i = 1; i <= n; ++i) {
      v1::Pose* p = r->add_reference_preview();
      p->set_x_m(4.0 * (r->t_s() + 0.5 * i));
    }
  };
  // No preview, or one of the wrong length: INVALID_ARGUMENT, nothing changes.
  v1::StepRequest r = d.Next();
  EXPECT_EQ(d.session().Step(r).status().code(), absl::StatusCode::kInvalidArgument);
  preview(&r, 19);
  EXPECT_EQ(d.session().Step(r).status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_FALSE(d.session().has_stepped());
  for (int k = 0; k < 300; ++k) {
    r = d.Next();
    preview(&r, 20);
    absl::StatusOr<v1::StepReply> reply = d.Step(r);
    ASSERT_TRUE(reply.ok()) << "step " << k << ": " << reply.status();
    EXPECT_LE(std::abs(reply->applied().surge_n()), 2e5);
    EXPECT_LE(std::abs(reply->applied().yaw_nm()), 3e5);
  }
  EXPECT_LT(std::abs(d.x()[1]), 0.5);
  EXPECT_NEAR(d.x()[0], 4.0 * 150, 2.0);
  // A step without a preview is still refused.
  EXPECT_EQ(d.session().Step(d.Next()).status().code(), absl::StatusCode::kInvalidArgument);
  // N = 1 cannot give the speed: refused at creation (with a path it is fine).
  req.mutable_config()->mutable_mpc()->set_horizon(1);
  req.mutable_config()->mutable_mpc()->set_control_horizon(1);
  EXPECT_EQ(Session::Create(req).status().code(), absl::StatusCode::kInvalidArgument);
  *req.mutable_path() = Request().path();
  EXPECT_TRUE(Session::Create(req).ok()) << Session::Create(req).status();
}

TEST(SessionTest, TimeJumpBeyondMaxStepGapIsRejectedAndChangesNothing) {
  for (v1::ObserverKind observer : {v1::OBSERVER_KIND_DIRECT, v1::OBSERVER_KIND_EKF}) {
    v1::CreateSessionRequest req = Request();
    req.mutable_config()->set_observer(observer);
    Driver a(Make(req)), b(Make(req));
    EXPECT_EQ(a.session().effective_config().max_step_gap_s(), 60.0);  // the default
    for (int k = 0; k < 10; ++k) {
      ASSERT_TRUE(a.Step().ok());
      ASSERT_TRUE(b.Step().ok());
    }
    const double last_t = a.session().last_t_s();
    const std::string before = a.session().Snapshot().SerializeAsString();
    for (double t : {last_t + 60.5, last_t + 1e6, 1e300}) {
      for (bool missing : {false, true}) {
        v1::StepRequest r = a.Next();
        r.set_t_s(t);
        r.set_pose_missing(missing);
        absl::StatusOr<v1::StepReply> reply = a.session().Step(r);
        EXPECT_EQ(reply.status().code(), absl::StatusCode::kInvalidArgument) << t;
        EXPECT_EQ(a.session().Snapshot().SerializeAsString(), before) << t;
      }
    }
    v1::StepRequest r = a.Next();
    r.set_t_s(last_t + 60.5);
    EXPECT_EQ(a.session().Step(r).status().message(),
              "t_s jumps 60.5 s ahead of the last step (at most 60 s)");
    for (int k = 0; k < 3; ++k) {
      ASSERT_TRUE(a.Step().ok());
      ASSERT_TRUE(b.Step().ok());
      ExpectSameReply(a.last(), b.last(), "after a rejected time jump");
    }
    // The bound itself is accepted, and resuming after it works.
    r = a.Next();
    r.set_t_s(a.session().last_t_s() + 60.0);
    r.set_pose_missing(true);
    absl::StatusOr<v1::StepReply> reply = a.session().Step(r);
    ASSERT_TRUE(reply.ok()) << reply.status();
  }
  // A configured bound.
  v1::CreateSessionRequest req = Request();
  req.mutable_config()->set_max_step_gap_s(2.0);
  Driver c(Make(req));
  ASSERT_TRUE(c.Step().ok());
  v1::StepRequest r = c.Next();
  r.set_t_s(c.session().last_t_s() + 2.5);
  EXPECT_EQ(c.session().Step(r).status().message(),
            "t_s jumps 2.5 s ahead of the last step (at most 2 s)");
  r.set_t_s(c.session().last_t_s() + 2.0);
  EXPECT_TRUE(c.session().Step(r).ok());
}

TEST(SessionTest, RestoreRejectsCorruptControllerStateAndTime) {
  for (v1::ObserverKind observer : {v1::OBSERVER_KIND_DIRECT, v1::OBSERVER_KIND_EKF}) {
    v1::CreateSessionRequest req = Request();
    req.mutable_config()->set_observer(observer);
    Driver a(Make(req));
    for (int k = 0; k < 5; ++k) ASSERT_TRUE(a.Step().ok());
    const v1::SessionSnapshot good = a.session().Snapshot();
    ASSERT_TRUE(Session::Restore(good).ok());
    auto rejected = [&](auto edit, const char* what) {
      v1::SessionSnapshot bad = good;
      edit(bad);
      absl::StatusOr<std::unique_ptr<Session>> s = Session::Restore(bad);
      EXPECT_EQ(s.status().code(), absl::StatusCode::kInvalidArgument) << what;
    };
    // MpcController's u_prev (the step-restored-nan-state reproducer).
    rejected([](v1::SessionSnapshot& s) { s.mutable_state()->mutable_mpc()->set_u_prev(0, kNaN); },
             "NaN u_prev");
    rejected([](v1::SessionSnapshot& s) { s.mutable_state()->mutable_mpc()->set_t_prev_s(kNaN); },
             "NaN time");
    rejected([](v1::SessionSnapshot& s) { s.set_last_t_s(kNaN); }, "NaN last_t_s");
    rejected(
        [](v1::SessionSnapshot& s) {
          // The observer's time far from the last step's: the EKF reproducers.
          v1::ObserverState* o = s.mutable_state()->mutable_mpc()->mutable_observer();
          if (o->has_ekf()) {
            o->mutable_ekf()->set_t_s(1e300);
          } else {
            o->mutable_direct()->set_t_s(1e300);
          }
        },
        "observer time");
  }
}

}  // namespace
}  // namespace shipctl
