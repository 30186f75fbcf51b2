// StepHistory: the ring's bound and order, After's cut, MakeStepRecord's
// fields (a missing pose is NaN, not a stale number), and no allocation per
// recorded step.
#include "server/service/step_history.h"

#include <cmath>
#include <cstdint>

#include "gtest/gtest.h"
#include "tests/testing/allocation_counter.h"

namespace shipctl {
namespace {

StepRecord At(uint64_t seq) {
  StepRecord r;
  r.seq = seq;
  r.t_s = 0.5 * static_cast<double>(seq);
  return r;
}

TEST(StepHistoryTest, KeepsTheLastCapacityStepsOldestFirst) {
  StepHistory history(4);
  EXPECT_TRUE(history.After(0, /*all=*/true).steps.empty());
  for (uint64_t seq = 10; seq < 17; ++seq) history.Append(At(seq));
  const StepHistory::Page page = history.After(0, /*all=*/true);
  EXPECT_EQ(page.capacity, 4u);
  EXPECT_EQ(page.recorded, 7u);
  ASSERT_EQ(page.steps.size(), 4u);
  for (int i = 0; i < 4; ++i) EXPECT_EQ(page.steps[i].seq, 13u + i);
}

TEST(StepHistoryTest, AfterReturnsOnlyLaterSeqs) {
  StepHistory history(8);
  for (uint64_t seq : {0, 1, 2, 5, 9}) history.Append(At(seq));  // seqs may skip
  EXPECT_EQ(history.After(0).steps.size(), 4u);
  ASSERT_EQ(history.After(2).steps.size(), 2u);
  EXPECT_EQ(history.After(2).steps[0].seq, 5u);
  EXPECT_EQ(history.After(4).steps[0].seq, 5u);
  EXPECT_TRUE(history.After(9).steps.empty());
  EXPECT_TRUE(history.After(100).steps.empty());
  EXPECT_EQ(history.After(100, /*all=*/true).steps.size(), 5u);
}

TEST(StepHistoryTest, CapacityIsAtLeastOneAndBytesGrowWithIt) {
  StepHistory history(0);
  EXPECT_EQ(history.capacity(), 1u);
  history.Append(At(1));
  history.Append(At(2));
  ASSERT_EQ(history.After(0).steps.size(), 1u);
  EXPECT_EQ(history.After(0).steps[0].seq, 2u);
  EXPECT_EQ(StepHistory::BytesFor(600) - StepHistory::BytesFor(100), 500 * sizeof(StepRecord));
}

// What a step adds to the session's work: making its record and appending it
// allocate nothing (the ring is allocated with the session).
TEST(StepHistoryTest, RecordingAStepAllocatesNothing) {
  if (!test_support::AllocationCountingAvailable()) GTEST_SKIP() << "no allocation counting here";
  StepHistory history(600);
  v1::StepRequest request;
  request.mutable_pose()->set_x_m(1);
  v1::StepReply reply;
  reply.mutable_applied()->set_surge_n(2);
  const v1::InputBounds bounds;
  long allocations = 0;
  {
    test_support::AllocationCounter counter;
    for (uint64_t seq = 0; seq < 2000; ++seq) {  // round the ring three times
      request.set_seq(seq);
      history.Append(MakeStepRecord(request, reply, bounds));
    }
    allocations = counter.count();
  }
  EXPECT_EQ(allocations, 0);
  EXPECT_EQ(history.After(0, /*all=*/true).recorded, 2000u);
}

TEST(StepHistoryTest, RecordTakesTheRequestTheReplyAndTheBounds) {
  v1::StepRequest request;
  request.set_seq(7);
  request.set_t_s(3.5);
  request.mutable_pose()->set_x_m(10);
  request.mutable_pose()->set_y_m(4);
  request.mutable_pose()->set_psi_rad(0.1);
  v1::StepReply reply;
  reply.mutable_reference()->set_x_m(13);
  reply.mutable_reference()->set_y_m(0);
  reply.mutable_applied()->set_surge_n(1000);
  reply.mutable_applied()->set_yaw_nm(-2000);
  reply.mutable_d_hat()->set_surge_n(5);
  reply.mutable_d_hat()->set_yaw_nm(-6);
  reply.mutable_nu_hat()->set_u_mps(3.9);
  reply.set_fallback(true);
  v1::InputBounds bounds;
  bounds.mutable_min()->set_surge_n(-2e5);
  bounds.mutable_max()->set_surge_n(2e5);
  bounds.mutable_min()->set_yaw_nm(-3e5);
  bounds.mutable_max()->set_yaw_nm(3e5);
  StepRecord r = MakeStepRecord(request, reply, bounds);
  EXPECT_EQ(r.seq, 7u);
  EXPECT_EQ(r.t_s, 3.5);
  EXPECT_EQ(r.x_m, 10);
  EXPECT_EQ(r.ref_x_m, 13);
  EXPECT_EQ(r.surge_n, 1000);
  EXPECT_EQ(r.yaw_nm, -2000);
  EXPECT_EQ(r.surge_min_n, -2e5);
  EXPECT_EQ(r.yaw_max_nm, 3e5);
  EXPECT_EQ(r.d_hat_yaw_nm, -6);
  EXPECT_EQ(r.u_mps, 3.9);
  EXPECT_TRUE(r.fallback);
  EXPECT_DOUBLE_EQ(r.tracking_error_m, 5);  // (3, 4)

  request.set_pose_missing(true);
  r = MakeStepRecord(request, reply, bounds);
  EXPECT_TRUE(r.pose_missing);
  EXPECT_TRUE(std::isnan(r.x_m));
  EXPECT_TRUE(std::isnan(r.tracking_error_m));
}

}  // namespace
}  // namespace shipctl
