// System identification of the 3-DOF ship model (ship_model.h) from a logged
// run: measured pose (x, y, psi) and the applied input (tau_u, tau_r), held
// from each sample's time to the next (ZOH), at any and possibly irregular
// sample times (rows may be missing; a sample may carry the input without a
// pose).
//
// Method, and why:
//  1. Initial guess by equation error. Local cubic polynomial fits of x, y,
//     psi over a window around each sample (Savitzky-Golay on irregular
//     time) give smoothed earth-frame velocities and accelerations, rotated
//     into the body frame (u, v, r and their rates). The model is linear in
//     its parameters theta = (m11, m22, m33, d11, d22, d33 [, m23, d23, d32,
//     du_quad, dv_quad, dr_quad]):
//       surge: m11 u' - m22 v r - m23 r^2 + d11 u + du_quad |u| u = tau_u
//       sway:  m22 v' + m23 r' + m11 u r + d22 v + d23 r + dv_quad |v| v = 0
//       yaw:   m33 r' + m23 (v' + u r) + (m22 - m11) u v + d32 v + d33 r
//              + dr_quad |r| r = tau_r
//     so stacked weighted least squares gives theta in one solve. It is fast
//     but biased: differentiating noisy poses twice leaves noise in the
//     regressors (errors in variables, which biases a slow hull's masses
//     towards 0) and smoothing lags fast dynamics. So it is solved at 1, 2,
//     4 and 8 times the window, each result starts step 2, and the lowest
//     output-error cost wins.
//  2. Refinement by output error: Levenberg-Marquardt on the pose residuals
//     of the model simulated (RK4, the input held per sample) over segments
//     of the log, each segment with its own free initial state (multiple
//     shooting without continuity), the pose residuals weighted by the noise
//     levels estimated from the polynomial fits. With white pose noise this
//     is the maximum-likelihood estimate, so it is unbiased and its standard
//     errors come from the Gauss-Newton information matrix (Schur complement
//     over the initial states). Segments keep the simulated pose from
//     drifting away (a heading error integrates into position), which keeps
//     the cost near quadratic.
//     Residuals that are not white mean the model does not explain the log
//     (a disturbance the log has no column for, a structure that does not
//     fit): such a fit is refused, since its standard errors would lie.
//  3. Validation: on the held-out end of the log, the identified model is
//     simulated over segments of the same length, each from its best-fit
//     initial state (the parameters fixed), and compared with the measured
//     pose (RMS).
//
// Identifiability. The input forces are known, so the scale is fixed and the
// masses themselves (not only ratios) are identifiable: m11, d11 from surge
// transients (surge steps), m33, d33 from yaw transients (zig-zags). The sway
// equation has no input: v is driven only through the Coriolis coupling
// m11 u r, so m22 and d22 need turns at speed (and m22 also enters surge and
// yaw through v r and (m22 - m11) u v). A straight run with constant input
// identifies none of the masses; IdentifyShip refuses such a log naming the
// parameters whose relative standard error exceeds the limit. In the full
// model m23, d23 and d32 need sway and yaw excited together, and separating
// each quadratic damping term from its linear one needs a range of speeds
// (rates); their standard errors say how well the log did.
#ifndef SHIPCTL_CONTROL_SYSTEM_IDENTIFICATION_H_
#define SHIPCTL_CONTROL_SYSTEM_IDENTIFICATION_H_

#include <vector>

#include "absl/status/statusor.h"
#include "absl/types/span.h"

#include "control/types.h"

namespace shipctl::control {

// One row of a log.
struct IdentificationSample {
  double t = 0;                      // s, strictly increasing
  Vector3d pose = Vector3d::Zero();  // x (m), y (m), psi (rad; wrapped or not)
  bool pose_valid = true;            // false: no pose at t, the input is still known
  Vector2d tau = Vector2d::Zero();   // applied input (N, N m), held over [t, t_next)
};

enum class IdentifiedModel {
  kDiagonal,  // m11 m22 m33 d11 d22 d33 (the paper's model)
  kFull,      // + m23 d23 d32 du_quad dv_quad dr_quad
};

struct IdentificationOptions {
  IdentifiedModel model = IdentifiedModel::kDiagonal;
  // The last part of the log's duration held out for validation, in [0.1, 0.5].
  double validation_fraction = 0.25;
  // Output-error segment length (s), > 0.
  double segment_s = 40.0;
  // Half width of the local polynomial fits (s), > 0; at least 4 median
  // sample times are taken.
  double smoothing_half_window_s = 2.0;
  // Longest RK4 step of the simulations (s), > 0.
  double integration_step_s = 0.05;
  // A diagonal parameter whose standard error exceeds this fraction of its
  // value is not identified by the log: FailedPrecondition.
  double max_relative_standard_error = 0.25;
  int max_iterations = 60;
  // The fit's residuals must be about white: an RMS autocorrelation
  // (IdentificationResult::residual_whiteness) above this is a model that
  // does not explain the log (FailedPrecondition), however small its
  // standard errors. In (0, 1].
  double max_residual_whiteness = 0.1;
};

// The logs IdentifyShip accepts at the least.
inline constexpr int kMinIdentificationSamples = 100;
inline constexpr double kMinIdentificationDurationS = 60.0;

struct IdentificationResult {
  ShipParams params;
  // One standard error per parameter, in the parameter's unit (0 for a term
  // the model does not estimate).
  ShipParams standard_error;
  // Pose noise estimated from the output-error residuals of the estimation part.
  double position_noise_m = 0;
  double heading_noise_rad = 0;
  // Simulated-vs-measured pose RMS on the held-out part (validation) and on
  // the estimation part (fit).
  double validation_position_rms_m = 0;
  double validation_heading_rms_rad = 0;
  double fit_position_rms_m = 0;
  double fit_heading_rms_rad = 0;
  double estimation_end_s = 0;  // the held-out part starts here
  // RMS over x, y, psi and lags 1..10 of the autocorrelation of the fit's
  // pose residuals, less the 1/sqrt(n) that n white residuals per channel
  // show by chance: about 0 when they are white (the right model's are the
  // pose noise), up to 1. Independent of the log's length for a given
  // correlation.
  double residual_whiteness = 0;
  int iterations = 0;  // Levenberg-Marquardt iterations
};

// OK, or InvalidArgument naming the option out of its range (validation
// fraction in [0.1, 0.5]; segment, smoothing window, integration step and
// standard-error limit finite and > 0; at least one iteration). IdentifyShip
// checks the same first.
absl::Status CheckIdentificationOptions(const IdentificationOptions& options);

// Identifies the model from a log.
// InvalidArgument: fewer than kMinIdentificationSamples samples with a pose,
// shorter than kMinIdentificationDurationS, a non-finite value, time not
// strictly increasing, or bad options. FailedPrecondition: the log does not
// excite the model (the parameters and why are named), the fit gives a
// non-physical model (negative mass or damping, m23^2 >= m22 m33), or its
// residuals are not white (an input the log lacks, e.g. a disturbance).
absl::StatusOr<IdentificationResult> IdentifyShip(absl::Span<const IdentificationSample> log,
                                                  const IdentificationOptions& options = {});

// The parameters' names in the order IdentifyShip estimates them
// ("m11", ..., "dr_quad"), and the value of the i-th.
inline constexpr int kIdentifiedParameterCount = 12;
const char* IdentifiedParameterName(int i);
double& IdentifiedParameter(ShipParams& p, int i);
double IdentifiedParameter(const ShipParams& p, int i);

}  // namespace shipctl::control

#endif  // SHIPCTL_CONTROL_SYSTEM_IDENTIFICATION_H_
