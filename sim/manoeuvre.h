// The open-loop identification manoeuvre of a scenario (scenario.proto
// Manoeuvre): surge steps and Kempf zig-zags, switched on the measured
// heading as a helmsman switches on the compass.
#ifndef SHIPCTL_SIM_MANOEUVRE_H_
#define SHIPCTL_SIM_MANOEUVRE_H_

#include <optional>

#include "absl/status/statusor.h"

#include "control/types.h"
#include "shipctl/sim/v1/scenario.pb.h"

namespace shipctl::sim {

class ZigZagManoeuvre {
 public:
  // InvalidArgument naming the phase when a value is not finite, there is no
  // phase, the first does not start at 0, the starts do not increase, or a
  // zig-zag phase has switch_heading_deg <= 0 (or >= 180).
  static absl::StatusOr<ZigZagManoeuvre> Create(const v1::Manoeuvre& manoeuvre);

  // The input at time t (non-decreasing between calls) given the measured
  // heading (rad, wrapped or not), or nullopt when the sample is missing
  // (the input then stays as it was).
  control::Vector2d Input(double t, std::optional<double> measured_heading);

 private:
  explicit ZigZagManoeuvre(const v1::Manoeuvre& m) : manoeuvre_(m) {}

  v1::Manoeuvre manoeuvre_;
  int phase_ = -1;
  bool have_base_ = false;
  double base_heading_ = 0;
  double last_heading_ = 0;  // unwrapped
  bool have_heading_ = false;
  double sign_ = 1;
};

}  // namespace shipctl::sim

#endif  // SHIPCTL_SIM_MANOEUVRE_H_
