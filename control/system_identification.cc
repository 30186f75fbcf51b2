#include "control/system_identification.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <string>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "absl/strings/str_join.h"
#include <Eigen/Dense>

#include "control/angles.h"
#include "control/discretization.h"
#include "control/ship_model.h"

namespace shipctl::control {
namespace {

using Eigen::MatrixXd;
using Eigen::VectorXd;

constexpr int kDiagonalCount = 6;
constexpr const char* kNames[kIdentifiedParameterCount] = {
    "m11", "m22", "m33", "d11", "d22", "d33", "m23", "d23", "d32", "du_quad", "dv_quad", "dr_quad"};

bool IsQuadratic(int i) { return i >= 9; }

// The log with its time relative to the first sample and the heading unwrapped.
struct Log {
  std::vector<double> t;
  std::vector<Vector3d> pose;
  std::vector<char> valid;
  std::vector<Vector2d> tau;
  int size() const { return static_cast<int>(t.size()); }
};

// Local cubic fit of the pose at one sample: value, first and second time derivatives.
struct LocalFit {
  bool ok = false;
  Vector3d pose, rate, accel;
  Vector2d tau;
};

}  // namespace

absl::Status CheckIdentificationOptions(const IdentificationOptions& o) {
  auto positive = [](double v) { return std::isfinite(v) && v > 0; };
  if (!(o.validation_fraction >= 0.1 && o.validation_fraction <= 0.5)) {
    return absl::InvalidArgumentError("validation_fraction must be in [0.1, 0.5]");
  }
  if (!positive(o.segment_s) || !positive(o.smoothing_half_window_s) ||
      !positive(o.integration_step_s) || !positive(o.max_relative_standard_error)) {
    return absl::InvalidArgumentError(
        "segment_s, smoothing_half_window_s, integration_step_s and max_relative_standard_error "
        "must be finite and > 0");
  }
  if (o.max_iterations < 1) return absl::InvalidArgumentError("max_iterations must be >= 1");
  if (!(o.max_residual_whiteness > 0)) {
    return absl::InvalidArgumentError("max_residual_whiteness must be > 0");
  }
  return absl::OkStatus();
}

namespace {

absl::StatusOr<Log> Prepare(absl::Span<const IdentificationSample> samples) {
  Log log;
  int valid_count = 0;
  double previous_psi = 0;
  bool have_psi = false;
  for (size_t i = 0; i < samples.size(); ++i) {
    const IdentificationSample& s = samples[i];
    if (!std::isfinite(s.t) || !s.tau.allFinite() || (s.pose_valid && !s.pose.allFinite())) {
      return absl::InvalidArgumentError(
          absl::StrCat("sample ", i, " (t = ", s.t, " s) has a value that is not finite"));
    }
    if (i > 0 && !(s.t > samples[i - 1].t)) {
      return absl::InvalidArgumentError(absl::StrCat("time is not strictly increasing at sample ",
                                                     i, " (t = ", s.t, " s after ",
                                                     samples[i - 1].t, " s)"));
    }
    if (i > 0 && s.t - samples[i - 1].t > kMaxIntegrationSpanS) {
      return absl::InvalidArgumentError(absl::StrCat("the log has a gap of ",
                                                     s.t - samples[i - 1].t, " s before sample ", i,
                                                     " (at most ", kMaxIntegrationSpanS, " s)"));
    }
    Vector3d pose = s.pose;
    if (s.pose_valid) {
      if (have_psi) pose[2] = UnwrapNear(pose[2], previous_psi);
      previous_psi = pose[2];
      have_psi = true;
      ++valid_count;
    }
    log.t.push_back(s.t - samples[0].t);
    log.pose.push_back(s.pose_valid ? pose : Vector3d::Zero());
    log.valid.push_back(s.pose_valid ? 1 : 0);
    log.tau.push_back(s.tau);
  }
  if (valid_count < kMinIdentificationSamples) {
    return absl::InvalidArgumentError(absl::StrCat("the log is too short: ", valid_count,
                                                   " samples with a pose (at least ",
                                                   kMinIdentificationSamples, ")"));
  }
  if (log.t.back() < kMinIdentificationDurationS) {
    return absl::InvalidArgumentError(absl::StrCat("the log is too short: ", log.t.back(),
                                                   " s (at least ", kMinIdentificationDurationS,
                                                   " s)"));
  }
  return log;
}

// Local cubic polynomial fits (Savitzky-Golay on irregular time) at every
// sample with a pose; the pooled residual variance estimates the noise.
std::vector<LocalFit> SmoothLog(const Log& log, double half_window, double* position_noise,
                                double* heading_noise) {
  std::vector<LocalFit> fits(log.size());
  double ss_pos = 0, ss_psi = 0, dof = 0;
  int lo = 0, hi = 0;
  for (int i = 0; i < log.size(); ++i) {
    if (!log.valid[i]) continue;
    while (log.t[lo] < log.t[i] - half_window) ++lo;
    while (hi < log.size() && log.t[hi] <= log.t[i] + half_window) ++hi;
    std::vector<int> idx;
    for (int j = lo; j < hi; ++j) {
      if (log.valid[j]) idx.push_back(j);
    }
    const int n = static_cast<int>(idx.size());
    if (n < 7) continue;
    MatrixXd a(n, 4);
    MatrixXd b(n, 5);
    for (int k = 0; k < n; ++k) {
      const double s = (log.t[idx[k]] - log.t[i]) / half_window;
      a.row(k) << 1, s, s * s, s * s * s;
      b.row(k) << log.pose[idx[k]].transpose(), log.tau[idx[k]].transpose();
    }
    const MatrixXd c = a.colPivHouseholderQr().solve(b);
    const MatrixXd res = a * c - b;
    ss_pos += res.col(0).squaredNorm() + res.col(1).squaredNorm();
    ss_psi += res.col(2).squaredNorm();
    dof += n - 4;
    LocalFit& f = fits[i];
    f.ok = true;
    f.pose = c.block<1, 3>(0, 0).transpose();
    f.rate = c.block<1, 3>(1, 0).transpose() / half_window;
    f.accel = 2.0 * c.block<1, 3>(2, 0).transpose() / (half_window * half_window);
    f.tau = c.block<1, 2>(0, 3).transpose();
  }
  *position_noise = dof > 0 ? std::sqrt(ss_pos / (2 * dof)) : 0;
  *heading_noise = dof > 0 ? std::sqrt(ss_psi / dof) : 0;
  return fits;
}

// Body velocity and acceleration from a fit: nu = J^T eta', nu' = J^T eta'' + J'^T eta'.
Vector6d BodyMotion(const LocalFit& f) {
  const double c = std::cos(f.pose[2]), s = std::sin(f.pose[2]);
  const double u = c * f.rate[0] + s * f.rate[1];
  const double v = -s * f.rate[0] + c * f.rate[1];
  const double r = f.rate[2];
  Vector6d m;
  m << u, v, r, c * f.accel[0] + s * f.accel[1] + r * v, -s * f.accel[0] + c * f.accel[1] - r * u,
      f.accel[2];
  return m;
}

Vector6d StateFromFit(const LocalFit& f) {
  const Vector6d m = BodyMotion(f);
  Vector6d x;
  x << f.pose, m.head<3>();
  return x;
}

// The regressor rows of the three equations of motion (header) at one sample.
void Regressors(const Vector6d& m, Eigen::Matrix<double, 3, kIdentifiedParameterCount>* rows) {
  const double u = m[0], v = m[1], r = m[2], du = m[3], dv = m[4], dr = m[5];
  rows->setZero();
  // m11 m22 m33 d11 d22 d33 m23 d23 d32 du dv dr
  rows->row(0) << du, -v * r, 0, u, 0, 0, -r * r, 0, 0, std::abs(u) * u, 0, 0;
  rows->row(1) << u * r, dv, 0, 0, v, 0, dr, r, 0, 0, std::abs(v) * v, 0;
  rows->row(2) << -u * v, u * v, dr, 0, 0, r, dv + u * r, 0, v, 0, 0, std::abs(r) * r;
}

std::string Describe(int i, double value, double se) {
  return absl::StrFormat("%s = %.4g +- %.2g", kNames[i], value, se);
}

// Equation-error least squares (the initial guess).
absl::StatusOr<ShipParams> EquationError(const Log& log, const std::vector<LocalFit>& fits,
                                         int estimation_end, int count) {
  std::vector<int> rows;
  for (int i = 0; i < estimation_end; ++i) {
    if (fits[i].ok) rows.push_back(i);
  }
  const int n = static_cast<int>(rows.size());
  if (n < 2 * count) {
    return absl::InvalidArgumentError(absl::StrCat(
        "the log is too short: ", n, " samples with a smoothed pose in its estimation part"));
  }
  MatrixXd a(3 * n, count);
  VectorXd b(3 * n);
  for (int k = 0; k < n; ++k) {
    Eigen::Matrix<double, 3, kIdentifiedParameterCount> reg;
    Regressors(BodyMotion(fits[rows[k]]), &reg);
    a.middleRows(3 * k, 3) = reg.leftCols(count);
    b.segment(3 * k, 3) << fits[rows[k]].tau[0], 0.0, fits[rows[k]].tau[1];
  }
  // Per-equation weights: start from the input scales, then the residuals'.
  Vector3d weight(1, 1, 1);
  {
    double su = 0, sr = 0;
    for (int k = 0; k < n; ++k) {
      su += b[3 * k] * b[3 * k];
      sr += b[3 * k + 2] * b[3 * k + 2];
    }
    su = std::sqrt(su / n);
    sr = std::sqrt(sr / n);
    if (!(su > 0)) {
      return absl::FailedPreconditionError(
          "the log does not excite the model: the surge force is zero throughout, so m11 and d11 "
          "are not identifiable (surge needs surge-force changes)");
    }
    if (!(sr > 0)) {
      return absl::FailedPreconditionError(
          "the log does not excite the model: the yaw moment is zero throughout, so m33, d33 "
          "(yaw) and m22, d22 (sway) are not identifiable (yaw needs yaw-moment changes, e.g. a "
          "zig-zag)");
    }
    weight << 1 / su, 1 / su, 1 / sr;
  }
  VectorXd theta;
  VectorXd se;
  for (int pass = 0; pass < 3; ++pass) {
    MatrixXd aw = a;
    VectorXd bw = b;
    for (int k = 0; k < n; ++k) {
      for (int e = 0; e < 3; ++e) {
        aw.row(3 * k + e) *= weight[e];
        bw[3 * k + e] *= weight[e];
      }
    }
    VectorXd scale = aw.colwise().norm().transpose();
    for (int j = 0; j < count; ++j) {
      if (!(scale[j] > 0)) scale[j] = 1;
    }
    const MatrixXd as = aw * scale.cwiseInverse().asDiagonal();
    Eigen::JacobiSVD<MatrixXd> svd(as, Eigen::ComputeThinU | Eigen::ComputeThinV);
    const VectorXd sv = svd.singularValues();
    if (!(sv[count - 1] > 1e-12 * sv[0])) {
      return absl::FailedPreconditionError(
          "the log does not excite the model: the equations of motion are singular in its data "
          "(does the ship move, turn and change speed?)");
    }
    theta = scale.cwiseInverse().asDiagonal() * svd.solve(bw);
    const VectorXd res = aw * theta - bw;
    const double s2 = res.squaredNorm() / std::max(1, 3 * n - count);
    const MatrixXd vinv = svd.matrixV() * sv.cwiseInverse().asDiagonal();
    se = (s2 * (vinv * vinv.transpose()).diagonal()).cwiseSqrt().cwiseQuotient(scale);
    Vector3d rms = Vector3d::Zero();
    for (int k = 0; k < n; ++k) {
      for (int e = 0; e < 3; ++e)
        rms[e] += std::pow((a.row(3 * k + e) * theta)(0) - b[3 * k + e], 2);
    }
    for (int e = 0; e < 3; ++e) {
      rms[e] = std::sqrt(rms[e] / n);
      if (rms[e] > 0) weight[e] = 1 / rms[e];
    }
  }
  // Surge and yaw are driven by the known inputs: a significant negative mass
  // or damping there is a wrong log (an input's sign or unit), an
  // insignificant one a log that does not excite it.
  for (int i : {0, 2, 3, 5}) {
    if (theta[i] > 0) continue;
    if (std::abs(theta[i]) > 3 * se[i]) {
      return absl::FailedPreconditionError(
          absl::StrCat("the identified model is not physical: ", Describe(i, theta[i], se[i]),
                       " is negative (is an input's sign or unit wrong?)"));
    }
    return absl::FailedPreconditionError(
        absl::StrCat("the log does not excite the model: ", Describe(i, theta[i], se[i]),
                     (i == 0 || i == 3) ? " (surge needs surge-force changes)"
                                        : " (yaw needs yaw-moment changes, e.g. a zig-zag)"));
  }
  ShipParams p;
  p.m11 = theta[0];
  p.m33 = theta[2];
  p.d11 = theta[3];
  p.d33 = theta[5];
  // Sway has no input: a poor equation-error value only starts the output
  // error from a rougher guess (the order of a ship's sway mass and damping).
  p.m22 = theta[1] > 0 ? theta[1] : 1.5 * p.m11;
  p.d22 = theta[4] > 0 ? theta[4] : p.m22;
  if (count > kDiagonalCount) {
    p.m23 = std::clamp(theta[6], -0.3 * std::sqrt(p.m22 * p.m33), 0.3 * std::sqrt(p.m22 * p.m33));
    p.d23 = theta[7];
    p.d32 = theta[8];
    p.du_quad = std::max(0.0, theta[9]);
    p.dv_quad = std::max(0.0, theta[10]);
    p.dr_quad = std::max(0.0, theta[11]);
  }
  return p;
}

// The parameters as the optimiser sees them: log-scaled for the six that are
// > 0, offset and scaled for the couplings and quadratic terms.
struct Coding {
  ShipParams base;
  VectorXd scale;  // per additive parameter
  int count = kDiagonalCount;

  ShipParams Decode(const VectorXd& phi) const {
    ShipParams p = base;
    for (int i = 0; i < count; ++i) {
      double& v = IdentifiedParameter(p, i);
      v = i < kDiagonalCount ? v * std::exp(phi[i]) : v + scale[i] * phi[i];
      if (IsQuadratic(i)) v = std::max(0.0, v);
    }
    return p;
  }
  double Derivative(const ShipParams& p, int i) const {  // d value / d phi
    return i < kDiagonalCount ? IdentifiedParameter(p, i) : scale[i];
  }
};

Coding MakeCoding(const ShipParams& initial, int count, const std::vector<LocalFit>& fits,
                  int estimation_end) {
  Coding coding;
  coding.base = initial;
  coding.count = count;
  coding.scale = VectorXd::Ones(kIdentifiedParameterCount);
  double umax = 0, vmax = 0, rmax = 0;
  for (int i = 0; i < estimation_end; ++i) {
    if (!fits[i].ok) continue;
    const Vector6d m = BodyMotion(fits[i]);
    umax = std::max(umax, std::abs(m[0]));
    vmax = std::max(vmax, std::abs(m[1]));
    rmax = std::max(rmax, std::abs(m[2]));
  }
  const ShipParams& b = coding.base;
  coding.scale[6] = 0.05 * std::sqrt(b.m22 * b.m33);
  coding.scale[7] = coding.scale[8] = 0.05 * std::sqrt(b.d22 * b.d33);
  coding.scale[9] = 0.1 * b.d11 / std::max(umax, 1e-3);
  coding.scale[10] = 0.1 * b.d22 / std::max(vmax, 1e-3);
  coding.scale[11] = 0.1 * b.d33 / std::max(rmax, 1e-4);
  return coding;
}

struct Segment {
  int begin = 0, end = 0;  // samples [begin, end); begin has a pose
  Vector6d x0 = Vector6d::Zero();
};

struct Weights {
  double position = 1, heading = 1;
};

int ResidualCount(const Log& log, const Segment& s) {
  int n = 0;
  for (int i = s.begin; i < s.end; ++i) n += log.valid[i] ? 3 : 0;
  return n;
}

// Pose residuals (measured - simulated) / noise over a segment.
void SegmentResiduals(const Log& log, const ShipParams& p, const Segment& s, const Vector6d& x0,
                      double max_step, const Weights& w, VectorXd* out) {
  out->resize(ResidualCount(log, s));
  Vector6d x = x0;
  int k = 0;
  const Vector2d zero = Vector2d::Zero();
  for (int i = s.begin; i < s.end; ++i) {
    if (i > s.begin) {
      const double dt = log.t[i] - log.t[i - 1];
      const int n = std::max(1, static_cast<int>(std::ceil(dt / max_step - 1e-9)));
      x = Rk4Step(p, x, log.tau[i - 1], zero, zero, dt, n);
    }
    if (!log.valid[i]) continue;
    (*out)[k++] = (log.pose[i][0] - x[0]) / w.position;
    (*out)[k++] = (log.pose[i][1] - x[1]) / w.position;
    (*out)[k++] = WrapToPi(log.pose[i][2] - x[2]) / w.heading;
  }
  if (!x.allFinite()) out->setConstant(1e100);
}

double Cost(const Log& log, const ShipParams& p, const std::vector<Segment>& segs,
            const std::vector<Vector6d>& x0, double max_step, const Weights& w) {
  double c = 0;
  VectorXd r;
  for (size_t j = 0; j < segs.size(); ++j) {
    SegmentResiduals(log, p, segs[j], x0[j], max_step, w, &r);
    c += r.squaredNorm();
  }
  return c;
}

struct Fit {
  ShipParams params;
  std::vector<Vector6d> x0;
  MatrixXd information;  // J^T J at the solution, (P + 6 S) square
  double cost = 0;
  int residuals = 0;
  int iterations = 0;
};

constexpr double kStateStep[6] = {1e-4, 1e-4, 1e-6, 1e-6, 1e-6, 1e-7};

// Levenberg-Marquardt over the (coded) parameters, if fit_params, and every
// segment's initial state.
Fit LevenbergMarquardt(const Log& log, const Coding& coding, bool fit_params,
                       const std::vector<Segment>& segs, std::vector<Vector6d> x0, double max_step,
                       const Weights& w, int max_iterations) {
  const int np = fit_params ? coding.count : 0;
  const int ns = static_cast<int>(segs.size());
  const int nz = np + 6 * ns;
  VectorXd phi = VectorXd::Zero(coding.count);
  ShipParams p = coding.Decode(phi);
  double cost = Cost(log, p, segs, x0, max_step, w);
  double lambda = 1e-3;
  Fit fit;
  MatrixXd h(nz, nz);
  VectorXd g(nz);
  auto linearise = [&]() {
    h.setZero();
    g.setZero();
    VectorXd r0, r1;
    for (int j = 0; j < ns; ++j) {
      SegmentResiduals(log, p, segs[j], x0[j], max_step, w, &r0);
      MatrixXd jac(r0.size(), np + 6);
      for (int i = 0; i < np; ++i) {
        VectorXd phi1 = phi;
        const double step = 1e-6;
        phi1[i] += step;
        SegmentResiduals(log, coding.Decode(phi1), segs[j], x0[j], max_step, w, &r1);
        jac.col(i) = (r1 - r0) / step;
      }
      for (int i = 0; i < 6; ++i) {
        Vector6d x1 = x0[j];
        const double step = kStateStep[i] * std::max(1.0, std::abs(x1[i]));
        x1[i] += step;
        SegmentResiduals(log, p, segs[j], x1, max_step, w, &r1);
        jac.col(np + i) = (r1 - r0) / step;
      }
      const MatrixXd jp = jac.leftCols(np), js = jac.rightCols(6);
      const int o = np + 6 * j;
      h.topLeftCorner(np, np) += jp.transpose() * jp;
      h.block(0, o, np, 6) += jp.transpose() * js;
      h.block(o, 0, 6, np) += js.transpose() * jp;
      h.block(o, o, 6, 6) += js.transpose() * js;
      g.head(np) += jp.transpose() * r0;
      g.segment(o, 6) += js.transpose() * r0;
    }
  };
  for (const Segment& s : segs) fit.residuals += ResidualCount(log, s);
  linearise();
  int it = 0;
  for (; it < max_iterations; ++it) {
    bool improved = false;
    while (lambda < 1e12) {
      MatrixXd damped = h;
      damped.diagonal() += lambda * h.diagonal().cwiseMax(1e-12);
      // Gauss-Newton on r + J dz: dz = -(J^T J)^-1 J^T r, damped.
      const VectorXd dz = -damped.ldlt().solve(g);
      if (!dz.allFinite()) {
        lambda *= 10;
        continue;
      }
      VectorXd phi1 = phi;
      phi1.head(np) += dz.head(np);
      std::vector<Vector6d> x1 = x0;
      for (int j = 0; j < ns; ++j) x1[j] += dz.segment<6>(np + 6 * j);
      const ShipParams p1 = coding.Decode(phi1);
      if (!p1.Validate().ok()) {
        lambda *= 10;
        continue;
      }
      const double c1 = Cost(log, p1, segs, x1, max_step, w);
      if (c1 < cost) {
        const double decrease = (cost - c1) / cost;
        phi = phi1;
        x0 = x1;
        p = p1;
        cost = c1;
        lambda = std::max(1e-9, lambda / 3);
        improved = decrease > 1e-9;
        linearise();
        break;
      }
      lambda *= 4;
    }
    if (!improved) break;
  }
  fit.params = p;
  fit.x0 = x0;
  // J^T J of the residuals with respect to phi (coded) and the initial states.
  fit.information = h;
  fit.cost = cost;
  fit.iterations = it;
  return fit;
}

// Segments of about segment_s over samples [from, to), each starting at a
// sample with a pose; a short tail joins the segment before it.
std::vector<Segment> MakeSegments(const Log& log, int from, int to, double segment_s) {
  std::vector<Segment> segs;
  int i = from;
  while (i < to && !log.valid[i]) ++i;
  while (i < to) {
    Segment s;
    s.begin = i;
    int e = i;
    while (e < to && log.t[e] < log.t[i] + segment_s) ++e;
    s.end = e;
    segs.push_back(s);
    i = e;
    while (i < to && !log.valid[i]) ++i;
  }
  if (segs.size() > 1 && log.t[segs.back().end - 1] - log.t[segs.back().begin] < 0.5 * segment_s) {
    segs[segs.size() - 2].end = segs.back().end;
    segs.pop_back();
  }
  return segs;
}

std::vector<Vector6d> InitialStates(const Log& log, const std::vector<LocalFit>& fits,
                                    const std::vector<Segment>& segs) {
  std::vector<Vector6d> x0;
  for (const Segment& s : segs) {
    int k = s.begin;
    while (k < s.end && !fits[k].ok) ++k;
    if (k == s.end) {
      Vector6d x = Vector6d::Zero();
      x.head<3>() = log.pose[s.begin];
      x0.push_back(x);
      continue;
    }
    Vector6d x = StateFromFit(fits[k]);
    x.head<3>() = log.pose[s.begin];
    x[2] = fits[k].pose[2];
    x0.push_back(x);
  }
  return x0;
}

// RMS of position and heading error (unweighted) over segments.
void PoseRms(const Log& log, const ShipParams& p, const std::vector<Segment>& segs,
             const std::vector<Vector6d>& x0, double max_step, double* position, double* heading) {
  double sp = 0, sh = 0;
  int n = 0;
  VectorXd r;
  for (size_t j = 0; j < segs.size(); ++j) {
    SegmentResiduals(log, p, segs[j], x0[j], max_step, Weights{}, &r);
    for (int k = 0; k + 2 < r.size(); k += 3) {
      sp += r[k] * r[k] + r[k + 1] * r[k + 1];
      sh += r[k + 2] * r[k + 2];
      ++n;
    }
  }
  *position = n > 0 ? std::sqrt(sp / n) : 0;
  *heading = n > 0 ? std::sqrt(sh / n) : 0;
}

// Residual whiteness: the RMS over x, y, psi and lags 1 .. kWhitenessLags of
// the pose residuals' autocorrelation within segments, less what n white
// residuals per channel show by chance (a mean square of 1/n). An effect
// size, not a test statistic: about 0 when the residuals are white, for a
// short log as for a long one, and it does not grow with the log's length (a
// Box-Pierce statistic, n times the mean square, would refuse every long log
// of a real hull for a slight correlation).
constexpr int kWhitenessLags = 10;
double ResidualWhiteness(const Log& log, const ShipParams& p, const std::vector<Segment>& segs,
                         const std::vector<Vector6d>& x0, double max_step) {
  double q = 0;
  int channels = 0;
  double chance = 0;  // sum over channels of 1/n
  for (int c = 0; c < 3; ++c) {
    double r0 = 0;
    double rk[kWhitenessLags] = {};
    int n = 0;
    VectorXd r;
    for (size_t j = 0; j < segs.size(); ++j) {
      SegmentResiduals(log, p, segs[j], x0[j], max_step, Weights{}, &r);
      const int m = static_cast<int>(r.size()) / 3;
      for (int i = 0; i < m; ++i) {
        r0 += r[3 * i + c] * r[3 * i + c];
        for (int k = 1; k <= kWhitenessLags && i + k < m; ++k) {
          rk[k - 1] += r[3 * i + c] * r[3 * (i + k) + c];
        }
      }
      n += m;
    }
    if (!(r0 > 0) || n == 0) continue;
    for (int k = 0; k < kWhitenessLags; ++k) q += (rk[k] / r0) * (rk[k] / r0);
    ++channels;
    chance += 1.0 / n;
  }
  if (channels == 0) return 0;
  return std::sqrt(std::max(0.0, q / (channels * kWhitenessLags) - chance / channels));
}

const char* Hint(int i) {
  switch (i) {
    case 0:
    case 3:
      return "surge needs surge-force changes";
    case 1:
    case 4:
      return "sway needs turns at speed";
    case 2:
    case 5:
      return "yaw needs yaw-moment changes, e.g. a zig-zag";
    default:
      return "";
  }
}

}  // namespace

const char* IdentifiedParameterName(int i) { return kNames[i]; }

double& IdentifiedParameter(ShipParams& p, int i) {
  double* fields[kIdentifiedParameterCount] = {&p.m11, &p.m22,     &p.m33,     &p.d11,
                                               &p.d22, &p.d33,     &p.m23,     &p.d23,
                                               &p.d32, &p.du_quad, &p.dv_quad, &p.dr_quad};
  return *fields[i];
}

double IdentifiedParameter(const ShipParams& p, int i) {
  return IdentifiedParameter(const_cast<ShipParams&>(p), i);
}

absl::StatusOr<IdentificationResult> IdentifyShip(absl::Span<const IdentificationSample> samples,
                                                  const IdentificationOptions& options) {
  if (absl::Status s = CheckIdentificationOptions(options); !s.ok()) return s;
  absl::StatusOr<Log> prepared = Prepare(samples);
  if (!prepared.ok()) return prepared.status();
  const Log& log = *prepared;
  const int count =
      options.model == IdentifiedModel::kFull ? kIdentifiedParameterCount : kDiagonalCount;

  IdentificationResult result;
  result.estimation_end_s = (1.0 - options.validation_fraction) * log.t.back();
  int estimation_end = 0;
  while (estimation_end < log.size() && log.t[estimation_end] < result.estimation_end_s) {
    ++estimation_end;
  }
  result.estimation_end_s += samples[0].t;

  double position_noise = 0, heading_noise = 0;
  // The window holds at least 9 samples at the log's median sample time.
  std::vector<double> dts;
  for (int i = 1; i < log.size(); ++i) dts.push_back(log.t[i] - log.t[i - 1]);
  std::nth_element(dts.begin(), dts.begin() + dts.size() / 2, dts.end());
  const double half_window = std::max(options.smoothing_half_window_s, 4 * dts[dts.size() / 2]);
  const std::vector<LocalFit> fits = SmoothLog(log, half_window, &position_noise, &heading_noise);
  const std::vector<Segment> segs = MakeSegments(log, 0, estimation_end, options.segment_s);
  Weights w{std::max(position_noise, 1e-4), std::max(heading_noise, 1e-5)};

  // The equation error's best window depends on the hull: a short one lags
  // fast dynamics least, a long one leaves the least noise in the
  // accelerations of a slow hull (whose masses the noise would bias towards
  // 0). Each of 1, 2, 4, 8 x the window starts the output error; the lowest
  // cost wins.
  Coding coding;
  Fit fit;
  std::vector<Vector6d> x0;
  absl::Status first_error;
  bool have_fit = false;
  for (double factor : {1.0, 2.0, 4.0, 8.0}) {
    if (factor > 1 && factor * half_window > 0.1 * log.t.back()) break;
    std::vector<LocalFit> window_fits;
    if (factor == 1) {
      window_fits = fits;
    } else {
      double ignored_p = 0, ignored_h = 0;
      window_fits = SmoothLog(log, factor * half_window, &ignored_p, &ignored_h);
    }
    absl::StatusOr<ShipParams> initial = EquationError(log, window_fits, estimation_end, count);
    if (!initial.ok()) {
      if (first_error.ok()) first_error = initial.status();
      continue;
    }
    Coding candidate = MakeCoding(*initial, count, window_fits, estimation_end);
    if (absl::Status v = candidate.base.Validate(); !v.ok()) {
      if (first_error.ok()) {
        first_error = absl::FailedPreconditionError(
            absl::StrCat("the identified model is not physical (equation error): ", v.message()));
      }
      continue;
    }
    Fit f = LevenbergMarquardt(log, candidate, true, segs, InitialStates(log, window_fits, segs),
                               options.integration_step_s, w, options.max_iterations);
    result.iterations += f.iterations;
    if (!have_fit || f.cost < fit.cost) {
      fit = f;
      coding = candidate;
      have_fit = true;
    }
  }
  if (!have_fit) return first_error;
  coding.base = fit.params;
  x0 = fit.x0;
  // A second pass weights the residuals by the noise the first one left.
  {
    PoseRms(log, fit.params, segs, fit.x0, options.integration_step_s, &result.fit_position_rms_m,
            &result.fit_heading_rms_rad);
    // Per axis: the position RMS is over both axes.
    w.position = std::max(result.fit_position_rms_m / std::sqrt(2.0), 1e-4);
    w.heading = std::max(result.fit_heading_rms_rad, 1e-5);
    fit = LevenbergMarquardt(log, coding, true, segs, x0, options.integration_step_s, w,
                             options.max_iterations);
    result.iterations += fit.iterations;
    PoseRms(log, fit.params, segs, fit.x0, options.integration_step_s, &result.fit_position_rms_m,
            &result.fit_heading_rms_rad);
    coding.base = fit.params;
    x0 = fit.x0;
  }
  // The final linearisation is at coding.base (phi = 0): one more pass of
  // zero iterations gives J^T J there with the final weights.
  fit = LevenbergMarquardt(log, coding, true, segs, x0, options.integration_step_s, w, 0);
  result.params = fit.params;
  result.position_noise_m = w.position;
  result.heading_noise_rad = w.heading;

  if (absl::Status s = result.params.Validate(); !s.ok()) {
    return absl::FailedPreconditionError(
        absl::StrCat("the identified model is not physical: ", s.message()));
  }

  // Standard errors: cov(phi) = s^2 [(J^T J)^-1]_pp.
  const int nz = static_cast<int>(fit.information.rows());
  const double s2 = fit.cost / std::max(1, fit.residuals - nz);
  const Eigen::LDLT<MatrixXd> ldlt(fit.information);
  MatrixXd cov = ldlt.solve(MatrixXd::Identity(nz, nz)) * s2;
  std::vector<std::string> unexcited;
  for (int i = 0; i < count; ++i) {
    const double var = cov(i, i);
    const double se = (ldlt.info() == Eigen::Success && var >= 0 && std::isfinite(var))
                          ? std::sqrt(var) * std::abs(coding.Derivative(result.params, i))
                          : std::numeric_limits<double>::infinity();
    IdentifiedParameter(result.standard_error, i) = se;
    if (i < kDiagonalCount) {
      const double value = IdentifiedParameter(result.params, i);
      if (!(se <= options.max_relative_standard_error * value)) {
        unexcited.push_back(absl::StrCat(Describe(i, value, se), " (", Hint(i), ")"));
      }
    }
  }
  if (!unexcited.empty()) {
    return absl::FailedPreconditionError(
        absl::StrCat("the log does not excite the model: the standard error exceeds ",
                     absl::StrFormat("%.0f", 100 * options.max_relative_standard_error),
                     " % of the value for ", absl::StrJoin(unexcited, ", ")));
  }

  result.residual_whiteness =
      ResidualWhiteness(log, result.params, segs, fit.x0, options.integration_step_s);
  if (!(result.residual_whiteness <= options.max_residual_whiteness)) {
    return absl::FailedPreconditionError(absl::StrFormat(
        "the model does not explain the log: its pose residuals are correlated (RMS "
        "autocorrelation %.3f over lags 1-%d, limit %.3f): the ship had an input the log does "
        "not have (a disturbance, a current) or the model's structure does not fit (try the full "
        "model)",
        result.residual_whiteness, kWhitenessLags, options.max_residual_whiteness));
  }

  // Validation on the held-out part: the parameters fixed, each segment's
  // initial state fitted.
  const std::vector<Segment> held_out =
      MakeSegments(log, estimation_end, log.size(), options.segment_s);
  if (held_out.empty()) {
    return absl::InvalidArgumentError("the held-out part of the log has no pose");
  }
  Coding fixed = coding;
  fixed.base = result.params;
  const Fit validation =
      LevenbergMarquardt(log, fixed, false, held_out, InitialStates(log, fits, held_out),
                         options.integration_step_s, w, options.max_iterations);
  PoseRms(log, result.params, held_out, validation.x0, options.integration_step_s,
          &result.validation_position_rms_m, &result.validation_heading_rms_rad);
  return result;
}

}  // namespace shipctl::control
