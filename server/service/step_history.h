// The recent steps of one session, for the live view (live_view.h): a ring
// of fixed capacity, allocated once when the session is made, that each
// answered step overwrites the oldest entry of. Appending copies a few
// doubles under the ring's own mutex (never the session's step lock, so a
// reader never waits for a step in progress, nor a step for more than a
// reader's copy); it allocates nothing.
//
// The history is this process's: it is not in snapshots, so a session
// restored from --state_dir, imported, or taken over from the shared session
// store starts with an empty one.
#ifndef SHIPCTL_SERVER_SERVICE_STEP_HISTORY_H_
#define SHIPCTL_SERVER_SERVICE_STEP_HISTORY_H_

#include <cstddef>
#include <cstdint>
#include <mutex>
#include <vector>

#include "absl/base/thread_annotations.h"

#include "shipctl/v1/control_service.pb.h"
#include "shipctl/v1/controller.pb.h"

namespace shipctl {

// One answered step, as the server saw it. Positions in m, headings in rad,
// forces in N, moments in N m. A value the step did not have (the measured
// pose of a step with pose_missing) is NaN.
struct StepRecord {
  uint64_t seq = 0;
  double t_s = 0;
  bool pose_missing = false;
  bool pose_rejected = false;            // the pose gate refused the measured pose
  bool fallback = false;                 // the solver failed; the previous input was kept
  double x_m = 0, y_m = 0, psi_rad = 0;  // measured pose
  double ref_x_m = 0, ref_y_m = 0, ref_psi_rad = 0;  // reference pose at t_s
  double surge_n = 0, yaw_nm = 0;                    // applied input
  double surge_min_n = 0, surge_max_n = 0;           // bounds on the applied input
  double yaw_min_nm = 0, yaw_max_nm = 0;
  double d_hat_surge_n = 0, d_hat_yaw_nm = 0;  // estimated disturbance
  double u_mps = 0, v_mps = 0, r_radps = 0;    // estimated body velocity
  // |measured - reference| position at t_s (along- and cross-track
  // together); NaN without a measured pose.
  double tracking_error_m = 0;
  double compute_time_us = 0;
};

// The record of a step: `request` as answered by `reply` under `bounds`.
StepRecord MakeStepRecord(const v1::StepRequest& request, const v1::StepReply& reply,
                          const v1::InputBounds& bounds);

// Thread-safe.
class StepHistory {
 public:
  // Keeps the last `capacity` (>= 1) steps.
  explicit StepHistory(size_t capacity);
  StepHistory(const StepHistory&) = delete;
  StepHistory& operator=(const StepHistory&) = delete;

  // Bytes a history of `capacity` steps holds (for the memory budget).
  static size_t BytesFor(size_t capacity);

  // Adds a step; seqs must increase (the session guarantees it). O(1), no
  // allocation.
  void Append(const StepRecord& record);

  struct Page {
    std::vector<StepRecord> steps;  // oldest first
    uint64_t recorded = 0;          // steps appended so far (kept or not)
    size_t capacity = 0;
  };
  // The kept steps whose seq is greater than `after_seq` (all of them with
  // `all`), oldest first.
  Page After(uint64_t after_seq, bool all = false) const;

  size_t capacity() const { return capacity_; }

 private:
  const size_t capacity_;
  mutable std::mutex mu_;
  std::vector<StepRecord> ring_ ABSL_GUARDED_BY(mu_);  // capacity_ entries
  size_t next_ ABSL_GUARDED_BY(mu_) = 0;               // where the next one goes
  size_t size_ ABSL_GUARDED_BY(mu_) = 0;
  uint64_t recorded_ ABSL_GUARDED_BY(mu_) = 0;
};

}  // namespace shipctl

#endif  // SHIPCTL_SERVER_SERVICE_STEP_HISTORY_H_
