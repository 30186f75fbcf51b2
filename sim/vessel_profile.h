// Vessel profiles: shipctl.sim.v1.VesselProfile as protobuf text
// (sim/vessels/*.textproto). A profile that loads is valid: every required
// field is set, and its ship, bounds and sample time are ones a controller
// configuration accepts (docs/configuration.md's ranges and rules).
#ifndef SHIPCTL_SIM_VESSEL_PROFILE_H_
#define SHIPCTL_SIM_VESSEL_PROFILE_H_

#include <string>

#include "absl/status/status.h"
#include "absl/status/statusor.h"

#include "shipctl/sim/v1/scenario.pb.h"
#include "shipctl/sim/v1/vessel.pb.h"

namespace shipctl::sim {

// InvalidArgument naming the first bad field ("ship.m11_kg", "length_m",
// "cruise_speed_mps", ...) and what is wrong with it, or OK.
absl::Status ValidateVesselProfile(const v1::VesselProfile& profile);

// Parses protobuf text and validates; InvalidArgument with the parser's
// line:column message or the validation's.
absl::StatusOr<v1::VesselProfile> ParseVesselProfile(const std::string& text);
// Reads, parses and validates a file; NotFound when it cannot be read, and
// the other errors prefixed with the path.
absl::StatusOr<v1::VesselProfile> LoadVesselProfileFile(const std::string& path);

// The steady surge speed of the profile's model at its largest forward
// thrust (d11 U + du_quad U^2 = bounds.max.surge_n), m/s.
double SteadySpeedAtFullThrust(const v1::VesselProfile& profile);

// Flies `scenario` with `profile` (a valid one): the controller's nominal
// model and bounds become the profile's ship and bounds, and the scenario's
// plant and plant_saturation are cleared, so the plant is the profile's hull
// too (a scenario's plant mismatch is a mismatch of its own ship). Everything
// else (path, sample time, horizon, weights, disturbances, sensors) stays
// the scenario's.
void ApplyVesselProfile(const v1::VesselProfile& profile, v1::Scenario* scenario);

}  // namespace shipctl::sim

#endif  // SHIPCTL_SIM_VESSEL_PROFILE_H_
