// Closed-loop metrics: RMS / max accumulators and latency percentiles.
#ifndef SHIPCTL_SIM_METRICS_H_
#define SHIPCTL_SIM_METRICS_H_

#include <array>
#include <cstdint>
#include <vector>

namespace shipctl::sim {

// Root mean square and maximum absolute value of a stream of samples.
class RmsMax {
 public:
  void Add(double v) {
    sum_sq_ += v * v;
    const double a = v < 0 ? -v : v;
    if (a > max_) max_ = a;
    ++n_;
  }
  double rms() const;
  double max() const { return max_; }
  int64_t count() const { return n_; }

 private:
  double sum_sq_ = 0.0;
  double max_ = 0.0;
  int64_t n_ = 0;
};

struct Percentiles {
  double p50 = 0, p99 = 0, p999 = 0, max = 0;
};

// Keeps every sample; percentiles by nearest rank.
class LatencySamples {
 public:
  void Add(double v) { v_.push_back(v); }
  bool empty() const { return v_.empty(); }
  Percentiles Compute() const;

 private:
  std::vector<double> v_;
};

// The metrics of one window of a run.
struct TrackingMetrics {
  RmsMax position_error_m;
  RmsMax heading_error_deg;
  std::array<RmsMax, 2> disturbance_error;  // d_hat - d, per input channel (N, N m)
  std::array<RmsMax, 2> disturbance;        // the true d, per channel
  std::array<RmsMax, 3> velocity_error;     // nu_hat - nu (u, v, r)
  LatencySamples step_time_us;
  LatencySamples rtt_us;
  int64_t bound_violations = 0;
  int64_t fallbacks = 0;
  int64_t pose_rejections = 0;  // replies with pose_rejected (outlier fixes)
  int64_t estimate_resets = 0;  // replies with estimates_reset
  int64_t steps = 0;
};

}  // namespace shipctl::sim

#endif  // SHIPCTL_SIM_METRICS_H_
