// Condensed output prediction over the horizon, eq. 16-17:
//
//   Y = [y_{k+1}; ...; y_{k+N}] = H v + b,     y = C x = [x, y, psi]
//   (psi + beta, the course, with PredictionConfig::course_output)
//
// as an affine function of the free inputs v = [u_k; ...; u_{k+Nc-1}]
// (absolute inputs, SI units; u_{k+i} = u_{k+Nc-1} for i >= Nc). The paper
// writes the same prediction with increments p = [du_k; ...] via the
// augmented model of eq. 8; the two are related by the invertible map
// v = u_{k-1} + L p (L block lower-triangular ones), see PaperAugmentedModel.
// Absolute inputs turn the actuator bounds into simple bounds.
//
// Three linearisations behind one class:
//  - kPaper: eq. 7 frozen at x_k, x_{i+1} = (I + Ta A(x_k)) x_i + Ta B u_i;
//  - kPaperJacobian: the same frozen Euler structure with the Jacobian
//    A_c = df/dx at x_k in place of A(x_k), and the linearisation's affine
//    term kept: x_{i+1} = (I + Ta A_c) x_i + Ta B u_i + Ta (f(x_k, 0) - A_c x_k)
//    (f with the disturbance and current of Build, as kLtv has them). A(x_k)
//    x_k equals f(x_k, 0) but A(x_k) misses d(J(psi) nu)/d psi and half of
//    the Coriolis derivative, so kPaper's prediction does not see that a
//    heading change moves the ship sideways;
//  - kLtv: successive linearisation of the full f along a nominal trajectory
//    (RK4 rollout of nominal inputs from x_k), with the exact Jacobians of the
//    RK4 map and the affine terms kept; includes d(J(psi) nu)/d psi.
// H is built by one forward recursion of the state sensitivity S_i =
// dx_i/dv (no matrix powers are recomputed per block).
#ifndef SHIPCTL_CONTROL_PREDICTION_H_
#define SHIPCTL_CONTROL_PREDICTION_H_

#include <vector>

#include "absl/status/statusor.h"
#include "control/limits.h"
#include "control/types.h"
#include <Eigen/Core>

namespace shipctl::control {

enum class LinearizationMode { kLtv, kPaper, kPaperJacobian };

// The fade of the course term towards rest (CourseMinusHeading): in full
// from this speed over ground (the paper's ship's), m/s, and from 0 at this
// fraction of it (written so that 0.6 m/s gives exactly 0.2 m/s).
inline constexpr double kDefaultCourseFadeSpeedMps = 0.6;
inline constexpr double kCourseFadeStartFraction = 0.2 / 0.6;

struct PredictionConfig {
  ShipParams ship;
  double sample_time_s = kDefaultSampleTimeS;  // Ta, in [kMinSampleTimeS, kMaxSampleTimeS]
  int horizon = 20;                            // N, 1..kMaxHorizon
  int control_horizon = 20;                    // Nc, 1..N
  LinearizationMode mode = LinearizationMode::kLtv;
  int rk4_substeps = 1;  // per sample, kLtv only
  // kLtv only: the third output is the course over ground chi = psi + beta
  // (beta = CourseMinusHeading, in Build's current), linearised along the
  // nominal trajectory, instead of the heading psi. Ignored by the frozen modes.
  bool course_output = false;
  // With course_output: the speed over ground from which the course is
  // weighed in full (the fade of CourseMinusHeading), m/s, finite and > 0.
  // A speed of the hull's own scale (config: mpc.course_fade_speed_mps).
  double course_fade_speed_mps = kDefaultCourseFadeSpeedMps;

  absl::Status Validate() const;
};

// The angle beta = course over ground - heading, rad, of a hull at heading
// psi with body velocity nu = (u, v, r) through the water in the earth-fixed
// current (north, east; m/s): the drift angle of a turn plus the crab angle
// of a current. With (u_g, v_g) the body-frame velocity over ground,
//   beta = s(u_g) atan2(v_g, u_g),
// s a smooth step from 0 at a third of fade_speed to 1 at fade_speed (and 0
// astern): under way it is exactly the direction of motion less the heading;
// towards rest, where the direction of motion means little and a small sway
// speed would swing it, the objective weighs the heading instead (the plain
// course made slow copies of the supply vessel's circle, at 0.12 and 0.3
// m/s, 3-5x worse). The fade is a speed of the hull's own scale, so that a
// geometrically similar hull at its similar speed fades alike
// (kDefaultCourseFadeSpeedMps is the paper's ship's). Exactly 0 when v = 0
// and there is no current.
double CourseMinusHeading(const Vector3d& nu, double psi, const Vector2d& current,
                          double fade_speed_mps);

// The paper's augmented model, eq. 8, for z = [x; u_{k-1}] and increments:
// z_{k+1} = A_bar z_k + B_bar du_k, y_k = C_bar z_k.
struct AugmentedModel {
  Eigen::Matrix<double, 8, 8> A_bar;
  Eigen::Matrix<double, 8, 2> B_bar;
  Eigen::Matrix<double, 3, 8> C_bar;
};
AugmentedModel PaperAugmentedModel(const ShipParams& p, const Vector6d& x, double ta);

class Predictor {
 public:
  // Preallocates every buffer; Build() does not allocate.
  explicit Predictor(const PredictionConfig& config);

  // Builds H (3N x 2Nc) and b (3N).
  //  x0:       current state estimate x_k (unwrapped heading)
  //  u_nominal: N nominal inputs for kLtv (e.g. the previous solution shifted);
  //             ignored for kPaper
  //  d_model:  input-channel disturbance the plant is expected to see on top
  //             of u (0 when d_hat is compensated); ignored for kPaper
  //  current:  earth-fixed current (north, east) in the kinematics; ignored
  //             for kPaper
  void Build(const Vector6d& x0, const std::vector<Vector2d>& u_nominal, const Vector2d& d_model,
             const Vector2d& current);

  const Eigen::MatrixXd& H() const { return h_; }
  const Eigen::VectorXd& b() const { return b_; }
  // Nominal states x_0..x_N of the last kLtv build (x_0 = x0).
  const std::vector<Vector6d>& nominal_states() const { return x_nom_; }
  // With course_output, the heading rows the course rows replaced: the
  // predicted heading psi_{k+1+i} = heading_rows().row(i) v + heading_offsets()[i]
  // (N x 2Nc and N; empty without course_output).
  const Eigen::MatrixXd& heading_rows() const { return h_heading_; }
  const Eigen::VectorXd& heading_offsets() const { return b_heading_; }
  const PredictionConfig& config() const { return config_; }

 private:
  PredictionConfig config_;
  Eigen::MatrixXd h_;
  Eigen::VectorXd b_;
  Eigen::MatrixXd h_heading_;
  Eigen::VectorXd b_heading_;
  Eigen::Matrix<double, 6, Eigen::Dynamic> s_;  // S_i = d x_i / d v
  Eigen::Matrix<double, 6, Eigen::Dynamic> tmp_;
  std::vector<Vector6d> x_nom_;
};

}  // namespace shipctl::control

#endif  // SHIPCTL_CONTROL_PREDICTION_H_
