#include "sim/manoeuvre.h"

#include <cmath>
#include <numbers>

#include "absl/strings/str_cat.h"

#include "control/angles.h"

namespace shipctl::sim {

absl::StatusOr<ZigZagManoeuvre> ZigZagManoeuvre::Create(const v1::Manoeuvre& m) {
  if (m.phases_size() == 0) return absl::InvalidArgumentError("manoeuvre: no phase");
  for (int i = 0; i < m.phases_size(); ++i) {
    const v1::ZigZagPhase& p = m.phases(i);
    const std::string where = absl::StrCat("manoeuvre: phase ", i, ": ");
    if (!std::isfinite(p.start_s()) || !std::isfinite(p.surge_n()) || !std::isfinite(p.yaw_nm()) ||
        !std::isfinite(p.switch_heading_deg())) {
      return absl::InvalidArgumentError(absl::StrCat(where, "a value is not finite"));
    }
    if (i == 0 && p.start_s() != 0) {
      return absl::InvalidArgumentError(absl::StrCat(where, "the first phase must start at 0"));
    }
    if (i > 0 && !(p.start_s() > m.phases(i - 1).start_s())) {
      return absl::InvalidArgumentError(absl::StrCat(where, "start_s must increase"));
    }
    // A magnitude: the sign alternates. A negative one would turn the ship
    // away from the switching heading for ever.
    if (p.yaw_nm() < 0) {
      return absl::InvalidArgumentError(
          absl::StrCat(where, "yaw_nm is the zig-zag's magnitude and must be >= 0"));
    }
    if (p.yaw_nm() != 0 && !(p.switch_heading_deg() > 0 && p.switch_heading_deg() < 180)) {
      return absl::InvalidArgumentError(
          absl::StrCat(where, "switch_heading_deg must be in (0, 180) for a zig-zag"));
    }
  }
  return ZigZagManoeuvre(m);
}

control::Vector2d ZigZagManoeuvre::Input(double t, std::optional<double> measured_heading) {
  if (measured_heading.has_value()) {
    last_heading_ =
        have_heading_ ? control::UnwrapNear(*measured_heading, last_heading_) : *measured_heading;
    have_heading_ = true;
  }
  int phase = phase_ < 0 ? 0 : phase_;
  while (phase + 1 < manoeuvre_.phases_size() && t >= manoeuvre_.phases(phase + 1).start_s()) {
    ++phase;
  }
  if (phase != phase_) {  // a new phase: its base heading, starboard first
    phase_ = phase;
    have_base_ = false;
    sign_ = 1;
  }
  if (!have_base_ && have_heading_) {
    base_heading_ = last_heading_;
    have_base_ = true;
  }
  const v1::ZigZagPhase& p = manoeuvre_.phases(phase_);
  if (p.yaw_nm() != 0 && have_base_ && measured_heading.has_value()) {
    const double turned = last_heading_ - base_heading_;
    const double limit = p.switch_heading_deg() * std::numbers::pi / 180.0;
    if (sign_ > 0 && turned >= limit) sign_ = -1;
    if (sign_ < 0 && turned <= -limit) sign_ = 1;
  }
  return control::Vector2d(p.surge_n(), p.yaw_nm() == 0 ? 0.0 : sign_ * p.yaw_nm());
}

}  // namespace shipctl::sim
