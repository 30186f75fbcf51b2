// Froude scaling of a scenario: the same run on a geometrically similar
// vessel `length_ratio` (lambda) times as long, in water of the same density
// under the same gravity. Lengths scale by lambda, times and speeds by
// sqrt(lambda), masses and forces by lambda^3, inertias by lambda^5, yaw
// moments by lambda^4; damping, gains, weights and noise figures by what
// their units make of those. A rigid-body model that is Froude-similar moves
// alike: the scaled run is the original one with every length times lambda
// and every time times sqrt(lambda), provided the controller's figures scale
// too.
//
// Explicit figures of the scenario are scaled, and so are the vessel's own
// figures left to the table (the paper's ship, its bounds, the default
// sample time: they are the vessel, written out first). Other defaults are
// not touched: a
// default sized by the vessel (the MPC's weights, the EKF's process noises,
// the pose gate's plausible speed and yaw rate) follows the scaled vessel by
// itself, which is what a run of the scaled scenario against the original
// checks; a default sized by the sensors or the sea (the pose gate's radius,
// the EKF's current noise) stays as it is, as a GNSS fix or a current would.
#ifndef SHIPCTL_SIM_FROUDE_SCALING_H_
#define SHIPCTL_SIM_FROUDE_SCALING_H_

#include "absl/status/statusor.h"

#include "shipctl/sim/v1/scenario.pb.h"
#include "shipctl/v1/types.pb.h"

namespace shipctl::sim {

// The ship's parameters of a vessel `length_ratio` times as long (all 12,
// the full-model and quadratic terms included). InvalidArgument unless
// length_ratio is finite and > 0.
absl::StatusOr<shipctl::v1::ShipParameters> FroudeScaled(const shipctl::v1::ShipParameters& ship,
                                                         double length_ratio);

// The scenario on a vessel `length_ratio` times as long: plant, path, start,
// disturbances, sensors, manoeuvre, durations and the controller's explicit
// figures. InvalidArgument unless length_ratio is finite and > 0, for a
// vessel the table's rules refuse (a partial ship, partial bounds), and for
// what has no Froude-similar form: the paper's disturbance (a fixed function
// of time in the paper's units), `ekf.initial_disturbance_sigma` (one figure
// for a force and a moment) and `los_pid.cross_track_integral_gain`, when
// set.
absl::StatusOr<v1::Scenario> FroudeScaled(const v1::Scenario& scenario, double length_ratio);

}  // namespace shipctl::sim

#endif  // SHIPCTL_SIM_FROUDE_SCALING_H_
