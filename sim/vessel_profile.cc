#include "sim/vessel_profile.h"

#include <cmath>
#include <string>

#include "absl/strings/str_cat.h"
#include "common/file.h"
#include "common/text_proto.h"
#include "config/config_convert.h"

namespace shipctl::sim {
namespace {

absl::Status Bad(const std::string& field, const std::string& what) {
  return absl::InvalidArgumentError(absl::StrCat("vessel profile: ", field, " ", what));
}

// A required positive figure: 0 is "missing", anything else not > 0 and
// finite is named with its value.
absl::Status RequirePositive(const std::string& field, double value) {
  if (value == 0) return Bad(field, "is missing (required, > 0)");
  if (!std::isfinite(value) || value < 0)
    return Bad(field, absl::StrCat("must be > 0, got ", value));
  return absl::OkStatus();
}

}  // namespace

double SteadySpeedAtFullThrust(const v1::VesselProfile& profile) {
  const double d = profile.ship().d11_kgps(), q = profile.ship().du_quad_kgpm();
  const double thrust = profile.bounds().max().surge_n();
  if (q == 0) return thrust / d;
  return (-d + std::sqrt(d * d + 4 * q * thrust)) / (2 * q);
}

absl::Status ValidateVesselProfile(const v1::VesselProfile& p) {
  if (p.name().empty()) return Bad("name", "is missing (required)");
  if (!p.has_ship()) return Bad("ship", "is missing (required: m11_kg ... d33_kgm2ps)");
  const shipctl::v1::ShipParameters& s = p.ship();
  const std::pair<const char*, double> six[] = {
      {"ship.m11_kg", s.m11_kg()},     {"ship.m22_kg", s.m22_kg()},
      {"ship.m33_kgm2", s.m33_kgm2()}, {"ship.d11_kgps", s.d11_kgps()},
      {"ship.d22_kgps", s.d22_kgps()}, {"ship.d33_kgm2ps", s.d33_kgm2ps()}};
  for (const auto& [field, value] : six) {
    if (absl::Status ok = RequirePositive(field, value); !ok.ok()) return ok;
  }
  if (!p.has_bounds()) return Bad("bounds", "is missing (required: min and max)");
  const shipctl::v1::InputBounds& b = p.bounds();
  const std::pair<const char*, double> maxima[] = {{"bounds.max.surge_n", b.max().surge_n()},
                                                   {"bounds.max.yaw_nm", b.max().yaw_nm()}};
  for (const auto& [field, value] : maxima) {
    if (absl::Status ok = RequirePositive(field, value); !ok.ok()) return ok;
  }
  // The hull must be able to coast (surge) and turn both ways (yaw).
  if (!std::isfinite(b.min().surge_n()) || b.min().surge_n() > 0) {
    return Bad("bounds.min.surge_n", absl::StrCat("must be <= 0, got ", b.min().surge_n()));
  }
  if (!std::isfinite(b.min().yaw_nm()) || b.min().yaw_nm() >= 0) {
    return Bad("bounds.min.yaw_nm", b.min().yaw_nm() == 0
                                        ? std::string("is missing (required, < 0)")
                                        : absl::StrCat("must be < 0, got ", b.min().yaw_nm()));
  }
  if (absl::Status ok = RequirePositive("length_m", p.length_m()); !ok.ok()) return ok;
  if (!std::isfinite(p.beam_m()) || p.beam_m() < 0) {
    return Bad("beam_m", absl::StrCat("must be >= 0 (0: not given), got ", p.beam_m()));
  }
  if (absl::Status ok = RequirePositive("cruise_speed_mps", p.cruise_speed_mps()); !ok.ok()) {
    return ok;
  }
  if (absl::Status ok = RequirePositive("sample_time_s", p.sample_time_s()); !ok.ok()) return ok;

  // The controller's ranges and rules across fields (masses, time
  // constants, m23, quadratic damping, peak accelerations, Ta).
  shipctl::v1::ControllerConfig config;
  *config.mutable_ship() = s;
  *config.mutable_bounds() = b;
  config.set_sample_time_s(p.sample_time_s());
  if (absl::StatusOr<shipctl::v1::ControllerConfig> e = EffectiveControllerConfig(config);
      !e.ok()) {
    return absl::InvalidArgumentError(absl::StrCat(
        "vessel profile: not a configuration the controller accepts: ", e.status().message()));
  }
  const double top = SteadySpeedAtFullThrust(p);
  if (!(p.cruise_speed_mps() < top)) {
    return Bad("cruise_speed_mps", absl::StrCat(p.cruise_speed_mps(),
                                                " is not below the model's steady speed at "
                                                "bounds.max.surge_n (",
                                                top, " m/s)"));
  }
  return absl::OkStatus();
}

absl::StatusOr<v1::VesselProfile> ParseVesselProfile(const std::string& text) {
  v1::VesselProfile p;
  if (absl::Status parsed = ParseTextProto(text, &p); !parsed.ok()) {
    return absl::InvalidArgumentError(absl::StrCat("vessel profile: line ", parsed.message()));
  }
  if (absl::Status ok = ValidateVesselProfile(p); !ok.ok()) return ok;
  return p;
}

absl::StatusOr<v1::VesselProfile> LoadVesselProfileFile(const std::string& path) {
  absl::StatusOr<std::string> text = ReadFile(path);
  if (!text.ok()) return absl::NotFoundError(absl::StrCat("cannot read vessel profile ", path));
  absl::StatusOr<v1::VesselProfile> p = ParseVesselProfile(*text);
  if (!p.ok()) return absl::InvalidArgumentError(absl::StrCat(path, ": ", p.status().message()));
  return p;
}

void ApplyVesselProfile(const v1::VesselProfile& profile, v1::Scenario* scenario) {
  shipctl::v1::ControllerConfig* c = scenario->mutable_controller();
  *c->mutable_ship() = profile.ship();
  *c->mutable_bounds() = profile.bounds();
  scenario->clear_plant();
  scenario->clear_plant_saturation();
}

}  // namespace shipctl::sim
