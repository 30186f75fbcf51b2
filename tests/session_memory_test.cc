// What a session really allocates, against what the session manager charges
// it (SessionMemoryCharge) and against the goal of at most 4x its request's
// encoded size plus a part fixed by its configuration. Measured with glibc's
// mallinfo2() (bytes in use, heap and mmap) around Create and a few steps,
// single-threaded; skipped under sanitizers, which replace malloc.
#include <malloc.h>

#include <cmath>
#include <cstdio>
#include <string>

#include "gtest/gtest.h"

#include "server/service/session_limits.h"
#include "server/service/session_manager.h"

#if defined(__SANITIZE_ADDRESS__) || defined(__SANITIZE_THREAD__)
#define SHIPCTL_SANITIZED 1
#elif defined(__has_feature)
#if __has_feature(address_sanitizer) || __has_feature(thread_sanitizer) || \
    __has_feature(memory_sanitizer)
#define SHIPCTL_SANITIZED 1
#endif
#endif
#ifndef SHIPCTL_SANITIZED
#define SHIPCTL_SANITIZED 0
#endif

namespace shipctl {
namespace {

size_t BytesInUse() {
  const struct mallinfo2 m = mallinfo2();
  return m.uordblks + m.hblkhd;
}

v1::CreateSessionRequest Base() {
  v1::CreateSessionRequest req;
  req.mutable_config();
  req.mutable_initial_pose();
  return req;
}

// n waypoints along x at 4 m/s; `minimal` leaves y = 0 and x = 0 (the
// smallest encoding a valid waypoint has: t_s only, 11 bytes).
v1::CreateSessionRequest Waypoints(int n, bool minimal) {
  v1::CreateSessionRequest req = Base();
  for (int i = 0; i < n; ++i) {
    v1::Waypoint* w = req.mutable_path()->add_waypoints();
    w->set_t_s(1.0 + i);
    if (!minimal) {
      w->set_x_m(4.0 * i + 0.5);
      w->set_y_m(30.0 * std::sin(0.01 * i) + 0.5);
    }
  }
  return req;
}

v1::CreateSessionRequest Lines(int n) {
  v1::CreateSessionRequest req = Base();
  for (int i = 0; i < n; ++i) {
    v1::LineSegment* l = req.mutable_path()->add_segments()->mutable_line();
    l->set_length_m(1);
    l->set_speed_mps(1);
  }
  return req;
}

struct Measured {
  size_t allocated = 0;  // what the live session holds
  size_t charged = 0;
  size_t request_bytes = 0;
};

// Creates the session, steps it (with predictions, so the solver and the
// cached reply reach their full size), frees everything transient and
// reports what stays allocated.
Measured Measure(const v1::CreateSessionRequest& request) {
  SessionManagerOptions options;
  options.start_reaper = false;
  options.limits.max_label_bytes = -1;  // measure beyond the default caps too
  SessionManager manager(options);
  Measured m;
  m.request_bytes = request.ByteSizeLong();
  std::string id;
  const size_t before = BytesInUse();
  {
    absl::StatusOr<v1::CreateSessionResponse> created = manager.Create(request);
    EXPECT_TRUE(created.ok()) << created.status();
    if (!created.ok()) return m;
    id = created->session_id();
    for (uint64_t k = 0; k < 3; ++k) {
      v1::StepRequest step;
      step.set_session_id(id);
      step.set_seq(k);
      step.set_t_s(1.0 + 0.5 * static_cast<double>(k));
      step.mutable_pose()->set_x_m(0.5 * static_cast<double>(k));
      step.set_want_prediction(true);
      absl::StatusOr<v1::StepReply> reply = manager.Step(step);
      EXPECT_TRUE(reply.ok()) << reply.status();
    }
  }
  // The id string lives on in the test; it is not the session's.
  const size_t after = BytesInUse();
  m.allocated = after > before ? after - before : 0;
  m.charged = manager.charged_memory_bytes();
  return m;
}

// The session's fixed part: the same configuration with a 2-waypoint path.
size_t FixedPart(v1::CreateSessionRequest request) {
  request.clear_path();
  request.clear_label();
  for (int i = 0; i < 2; ++i) request.mutable_path()->add_waypoints()->set_t_s(1.0 + i);
  return Measure(request).allocated;
}

void Report(const char* what, const Measured& m, size_t fixed) {
  std::printf(
      "%-34s request %9zu B  allocated %10zu B  charged %10zu B  (%.2f x request above "
      "the fixed %zu B)\n",
      what, m.request_bytes, m.allocated, m.charged,
      m.request_bytes > 0 ? static_cast<double>(m.allocated > fixed ? m.allocated - fixed : 0) /
                                static_cast<double>(m.request_bytes)
                          : 0.0,
      fixed);
}

class SessionMemoryTest : public ::testing::Test {
 protected:
  void SetUp() override {
    if (SHIPCTL_SANITIZED) GTEST_SKIP() << "a sanitizer replaces malloc: mallinfo2 sees nothing";
    Measure(Waypoints(2, true));  // warm up: one-time allocations of protobuf, Eigen
  }

  // allocated <= charged, and allocated <= 4 x request + the fixed part.
  void Check(const char* what, const v1::CreateSessionRequest& request) {
    const size_t fixed = FixedPart(request);
    const Measured m = Measure(request);
    Report(what, m, fixed);
    EXPECT_LE(m.allocated, m.charged) << what << ": the manager charges less than it allocates";
    EXPECT_LE(m.allocated, 4 * m.request_bytes + fixed) << what;
    // The charge is an upper bound, but not a wasteful one.
    EXPECT_LE(m.charged, 8 * m.allocated + (256 << 10)) << what;
  }
};

// A session keeps its request without the path's elements by copying the
// other fields one by one (session/session.cc): a new field of these
// messages must be added there too.
TEST(SessionRequestCopyTest, KnowsEveryFieldOfTheRequestAndThePath) {
  EXPECT_EQ(v1::CreateSessionRequest::descriptor()->field_count(), 5);
  EXPECT_EQ(v1::PathSpec::descriptor()->field_count(), 4);
}

TEST_F(SessionMemoryTest, ManyWaypointsCostAtMostFourTimesTheirRequest) {
  Check("40000 waypoints (t, x, y)", Waypoints(40000, false));
  Check("40000 waypoints (t only, 11 B each)", Waypoints(40000, true));
}

TEST_F(SessionMemoryTest, ManySegmentsCostAtMostFourTimesTheirRequest) {
  Check("20000 line segments (22 B each)", Lines(20000));
}

TEST_F(SessionMemoryTest, AHugeLabelCostsAboutItsSize) {
  v1::CreateSessionRequest request = Waypoints(2, true);
  request.set_label(std::string(1 << 20, 'x'));
  Check("1 MiB label", request);
}

TEST_F(SessionMemoryTest, TheChargeCoversTheLargestConfigurations) {
  v1::CreateSessionRequest request = Waypoints(400, false);
  Check("default config, 400 waypoints", request);
  request.mutable_config()->mutable_mpc()->set_horizon(200);
  Check("N = Nc = 200, QP", request);
  request.mutable_config()->mutable_mpc()->mutable_rate_max()->set_surge_n(1000);
  request.mutable_config()->mutable_mpc()->mutable_rate_max()->set_yaw_nm(1000);
  Check("N = Nc = 200, QP, rate bounds", request);
  request = Waypoints(400, false);
  v1::MpcConfig& mpc = *request.mutable_config()->mutable_mpc();
  mpc.set_horizon(10);
  mpc.set_solver(v1::SOLVER_KIND_GA);
  mpc.mutable_ga()->set_population(10000);
  mpc.mutable_ga()->set_generations(1);
  Check("N = Nc = 10, GA population 10000", request);
  mpc.set_horizon(200);
  mpc.set_control_horizon(1);
  Check("N = 200, Nc = 1, GA population 10000", request);
  request.mutable_config()->set_kind(v1::CONTROLLER_KIND_LOS_PID);
  request.mutable_config()->mutable_mpc()->Clear();
  Check("LOS+PID", request);
}

}  // namespace
}  // namespace shipctl
