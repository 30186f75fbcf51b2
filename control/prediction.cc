#include "control/prediction.h"

#include <algorithm>
#include <cmath>

#include "absl/strings/str_cat.h"
#include "control/discretization.h"
#include "control/ship_model.h"

namespace shipctl::control {

absl::Status PredictionConfig::Validate() const {
  if (absl::Status s = ship.Validate(); !s.ok()) return s;
  if (!ValidSampleTime(sample_time_s)) {
    return absl::InvalidArgumentError(absl::StrCat("sample time must be in [", kMinSampleTimeS,
                                                   ", ", kMaxSampleTimeS, "] s, got ",
                                                   sample_time_s));
  }
  if (horizon < 1 || horizon > kMaxHorizon) {
    return absl::InvalidArgumentError(
        absl::StrCat("horizon N must be in 1..", kMaxHorizon, ", got ", horizon));
  }
  if (control_horizon < 1 || control_horizon > horizon) {
    return absl::InvalidArgumentError(
        absl::StrCat("control horizon Nc must be in 1..N (", horizon, "), got ", control_horizon));
  }
  if (rk4_substeps < 1 || rk4_substeps > 100) {
    return absl::InvalidArgumentError("rk4 substeps must be in 1..100");
  }
  if (!std::isfinite(course_fade_speed_mps) || course_fade_speed_mps <= 0) {
    return absl::InvalidArgumentError(
        absl::StrCat("course fade speed must be finite and > 0 m/s, got ", course_fade_speed_mps));
  }
  return absl::OkStatus();
}

namespace {

// The body-frame velocity over ground (u_g, v_g) of a hull at heading psi
// moving at (u, v) through the water in the earth-fixed current: the
// current rotated into the body frame (J(psi)^T) added.
Vector2d BodyVelocityOverGround(double u, double v, double psi, const Vector2d& current) {
  const double c = std::cos(psi), s = std::sin(psi);
  return Vector2d(u + c * current[0] + s * current[1], v - s * current[0] + c * current[1]);
}

// beta of the velocity over ground (u_g, v_g) in the body frame
// (CourseMinusHeading), and its derivatives.
double DriftAngleOverGround(double ug, double vg, double fade_speed, double* d_ug, double* d_vg) {
  *d_ug = *d_vg = 0;
  const double fade_start = kCourseFadeStartFraction * fade_speed;
  if (ug <= fade_start) return 0;
  const double angle = std::atan2(vg, ug);
  const double inv = 1.0 / (ug * ug + vg * vg);
  if (ug >= fade_speed) {
    *d_ug = -vg * inv;
    *d_vg = ug * inv;
    return angle;
  }
  // s = 3 z^2 - 2 z^3 (C1 at both ends), z the place in the fade.
  const double width = fade_speed - fade_start;
  const double z = (ug - fade_start) / width;
  const double s = z * z * (3 - 2 * z), ds = 6 * z * (1 - z) / width;
  *d_ug = ds * angle - s * vg * inv;
  *d_vg = s * ug * inv;
  return s * angle;
}

}  // namespace

double CourseMinusHeading(const Vector3d& nu, double psi, const Vector2d& current,
                          double fade_speed_mps) {
  const Vector2d g = BodyVelocityOverGround(nu[0], nu[1], psi, current);
  double gu = 0, gv = 0;
  return DriftAngleOverGround(g[0], g[1], fade_speed_mps, &gu, &gv);
}

AugmentedModel PaperAugmentedModel(const ShipParams& p, const Vector6d& x, double ta) {
  AugmentedModel m;
  m.A_bar.setZero();
  m.A_bar.topLeftCorner<6, 6>() = Matrix6d::Identity() + ta * BilinearA(p, x);  // eq. 7
  m.A_bar.topRightCorner<6, 2>() = ta * InputMatrixB(p);
  m.A_bar.bottomRightCorner<2, 2>().setIdentity();
  m.B_bar.topRows<6>() = ta * InputMatrixB(p);
  m.B_bar.bottomRows<2>().setIdentity();
  m.C_bar.setZero();
  m.C_bar.leftCols<3>().setIdentity();
  return m;
}

Predictor::Predictor(const PredictionConfig& config) : config_(config) {
  const int n = config_.horizon, nc = config_.control_horizon;
  h_.setZero(3 * n, 2 * nc);
  b_.setZero(3 * n);
  s_.setZero(6, 2 * nc);
  tmp_.setZero(6, 2 * nc);
  x_nom_.assign(n + 1, Vector6d::Zero());
  if (config_.course_output && config_.mode == LinearizationMode::kLtv) {
    h_heading_.setZero(n, 2 * nc);
    b_heading_.setZero(n);
  }
}

void Predictor::Build(const Vector6d& x0, const std::vector<Vector2d>& u_nominal,
                      const Vector2d& d_model, const Vector2d& current) {
  const int n = config_.horizon, nc = config_.control_horizon;
  const double ta = config_.sample_time_s;
  s_.setZero();
  Vector6d s_aff = x0;  // affine part: x_i = S_i v + s_aff_i

  // The frozen models: one A, B (and affine c) for the whole horizon.
  const bool frozen = config_.mode != LinearizationMode::kLtv;
  const bool course = config_.course_output && !frozen;
  Matrix6d a_paper;
  Matrix62d b_paper;
  Vector6d c_paper = Vector6d::Zero();
  if (config_.mode == LinearizationMode::kPaper) {
    a_paper = Matrix6d::Identity() + ta * BilinearA(config_.ship, x0);  // eq. 7, frozen at x_k
    b_paper = ta * InputMatrixB(config_.ship);
  } else if (config_.mode == LinearizationMode::kPaperJacobian) {
    // f is affine in tau, so linearising at (x_k, any u) gives the same A, B, c.
    const ShipJacobians jac = ShipDynamicsJacobians(config_.ship, x0);
    a_paper = Matrix6d::Identity() + ta * jac.A;
    b_paper = ta * jac.B;
    c_paper =
        ta * (ShipDynamics(config_.ship, x0, Vector2d::Zero(), d_model, current) - jac.A * x0);
  }
  x_nom_[0] = x0;
  DiscreteStep step;
  for (int i = 0; i < n; ++i) {
    const int j = std::min(i, nc - 1);         // block of v that drives u_{k+i}
    const int live = 2 * std::min(i + 1, nc);  // columns of S that can be non-zero
    const Matrix6d* a;
    const Matrix62d* b;
    Vector6d c;  // affine term of x_{i+1} = A x_i + B u_i + c
    if (frozen) {
      a = &a_paper;
      b = &b_paper;
      c = c_paper;
    } else {
      const Vector2d& ubar = u_nominal[i];
      Rk4StepWithJacobians(config_.ship, x_nom_[i], ubar, d_model, current, ta,
                           config_.rk4_substeps, &step);
      x_nom_[i + 1] = step.x_next;
      a = &step.A;
      b = &step.B;
      c = step.x_next - step.A * x_nom_[i] - step.B * ubar;
    }
    tmp_.leftCols(live).noalias() = (*a) * s_.leftCols(live);
    s_.leftCols(live) = tmp_.leftCols(live);
    s_.block<6, 2>(0, 2 * j) += *b;
    s_aff = (*a) * s_aff + c;
    h_.block(3 * i, 0, 3, 2 * nc) = s_.topRows<3>();
    b_.segment<3>(3 * i) = s_aff.head<3>();
    if (course) {
      // chi = psi + beta(psi, u, v) ~ psi + beta_nom + g' ([psi; u; v] -
      // nominal): the path follows the course over ground, and an
      // underactuated hull's heading differs from it by the drift angle it
      // slides at (in a turn, and while its sway builds or decays) and by
      // the crab angle of a current.
      h_heading_.row(i) = h_.row(3 * i + 2);
      b_heading_[i] = b_[3 * i + 2];
      const Vector6d& xn = x_nom_[i + 1];
      const Vector2d g = BodyVelocityOverGround(xn[kU], xn[kV], xn[kPsi], current);
      const double ug = g[0], vg = g[1];
      double gu = 0, gv = 0;  // d beta / d(u_g, v_g)
      const double beta = DriftAngleOverGround(ug, vg, config_.course_fade_speed_mps, &gu, &gv);
      // d(u_g, v_g) / d psi = (v_g - v, -(u_g - u)).
      const double gpsi = gu * (vg - xn[kV]) - gv * (ug - xn[kU]);
      h_.row(3 * i + 2) += gpsi * s_.row(kPsi) + gu * s_.row(kU) + gv * s_.row(kV);
      b_[3 * i + 2] += gpsi * (s_aff[kPsi] - xn[kPsi]) + gu * (s_aff[kU] - xn[kU]) +
                       gv * (s_aff[kV] - xn[kV]) + beta;
    }
  }
}

}  // namespace shipctl::control
