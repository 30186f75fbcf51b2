#include "server/service/step_history.h"

#include <algorithm>
#include <cmath>
#include <limits>

namespace shipctl {

StepRecord MakeStepRecord(const v1::StepRequest& request, const v1::StepReply& reply,
                          const v1::InputBounds& bounds) {
  constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
  StepRecord r;
  r.seq = request.seq();
  r.t_s = request.t_s();
  r.pose_missing = request.pose_missing();
  r.pose_rejected = reply.pose_rejected();
  r.fallback = reply.fallback();
  if (request.pose_missing()) {
    r.x_m = r.y_m = r.psi_rad = kNaN;
  } else {
    r.x_m = request.pose().x_m();
    r.y_m = request.pose().y_m();
    r.psi_rad = request.pose().psi_rad();
  }
  r.ref_x_m = reply.reference().x_m();
  r.ref_y_m = reply.reference().y_m();
  r.ref_psi_rad = reply.reference().psi_rad();
  r.surge_n = reply.applied().surge_n();
  r.yaw_nm = reply.applied().yaw_nm();
  r.surge_min_n = bounds.min().surge_n();
  r.surge_max_n = bounds.max().surge_n();
  r.yaw_min_nm = bounds.min().yaw_nm();
  r.yaw_max_nm = bounds.max().yaw_nm();
  r.d_hat_surge_n = reply.d_hat().surge_n();
  r.d_hat_yaw_nm = reply.d_hat().yaw_nm();
  r.u_mps = reply.nu_hat().u_mps();
  r.v_mps = reply.nu_hat().v_mps();
  r.r_radps = reply.nu_hat().r_radps();
  r.tracking_error_m =
      request.pose_missing() ? kNaN : std::hypot(r.x_m - r.ref_x_m, r.y_m - r.ref_y_m);
  r.compute_time_us = reply.compute_time_us();
  return r;
}

StepHistory::StepHistory(size_t capacity)
    : capacity_(std::max<size_t>(capacity, 1)), ring_(capacity_) {}

size_t StepHistory::BytesFor(size_t capacity) {
  return sizeof(StepHistory) + std::max<size_t>(capacity, 1) * sizeof(StepRecord);
}

void StepHistory::Append(const StepRecord& record) {
  std::lock_guard<std::mutex> lock(mu_);
  ring_[next_] = record;
  next_ = (next_ + 1) % capacity_;
  size_ = std::min(size_ + 1, capacity_);
  ++recorded_;
}

StepHistory::Page StepHistory::After(uint64_t after_seq, bool all) const {
  Page page;
  page.capacity = capacity_;
  std::lock_guard<std::mutex> lock(mu_);
  page.recorded = recorded_;
  const size_t oldest = (next_ + capacity_ - size_) % capacity_;
  // Seqs increase along the ring: skip to the first one after after_seq.
  size_t skip = 0;
  if (!all) {
    while (skip < size_ && ring_[(oldest + skip) % capacity_].seq <= after_seq) ++skip;
  }
  page.steps.reserve(size_ - skip);
  for (size_t i = skip; i < size_; ++i) page.steps.push_back(ring_[(oldest + i) % capacity_]);
  return page;
}

}  // namespace shipctl
