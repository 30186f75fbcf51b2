// The condensed output prediction Y = H v + b of eq. 16-17: the paper's
// frozen model (eq. 7) against a direct simulation and against the paper's
// own augmented increment form (eq. 8, 16-17, explicit powers of A_bar); the
// same structure with the full model's Jacobian (kPaperJacobian) against its
// own direct simulation and the nonlinear Euler step; the LTV linearisation
// against RK4 rollouts; control horizon and sizes.
#include "control/prediction.h"

#include <cmath>
#include <numbers>
#include <random>
#include <string>
#include <vector>

#include "control/discretization.h"
#include "control/ship_model.h"
#include <Eigen/Dense>
#include <gtest/gtest.h>

namespace shipctl::control {
namespace {

using Eigen::MatrixXd;
using Eigen::VectorXd;

Vector6d SomeState() {
  Vector6d x;
  x << 12.0, -7.0, 0.35, 3.6, -0.08, 0.012;
  return x;
}

// v = [u_k; ...; u_{k+Nc-1}] of inputs near the steady 4 m/s straight run.
VectorXd RandomInputs(std::mt19937_64& rng, int nc) {
  std::uniform_real_distribution<double> tu(-1.2e5, 1.8e5), tr(-2.5e5, 2.5e5);
  VectorXd v(2 * nc);
  for (int i = 0; i < nc; ++i) v.segment<2>(2 * i) = Vector2d(tu(rng), tr(rng));
  return v;
}

Vector2d InputAt(const VectorXd& v, int i, int nc) { return v.segment<2>(2 * std::min(i, nc - 1)); }

PredictionConfig Config(LinearizationMode mode, int n, int nc) {
  PredictionConfig c;
  c.mode = mode;
  c.horizon = n;
  c.control_horizon = nc;
  return c;
}

// Relative comparison of two stacked predictions.
void ExpectPredictionNear(const VectorXd& y, const VectorXd& ref, double rel, const char* what) {
  ASSERT_EQ(y.size(), ref.size()) << what;
  const double scale = 1.0 + ref.cwiseAbs().maxCoeff();
  for (int i = 0; i < y.size(); ++i) {
    EXPECT_NEAR(y[i], ref[i], rel * scale)
        << what << " entry " << i << " (stage " << i / 3 + 1 << ")";
  }
}

// ---------------------------------------------------------------------------
// kPaper

// Eq. 7 simulated directly: x_{i+1} = (I + Ta A(x_k)) x_i + Ta B u_i.
VectorXd SimulateEq7(const ShipParams& p, const Vector6d& x0, double ta, const VectorXd& v, int n,
                     int nc) {
  const Matrix6d a = Matrix6d::Identity() + ta * BilinearA(p, x0);
  const Matrix62d b = ta * InputMatrixB(p);
  VectorXd y(3 * n);
  Vector6d x = x0;
  for (int i = 0; i < n; ++i) {
    x = a * x + b * InputAt(v, i, nc);
    y.segment<3>(3 * i) = x.head<3>();
  }
  return y;
}

TEST(PredictionTest, PaperModeEqualsADirectSimulationOfEq7) {
  std::mt19937_64 rng(1);
  for (const auto& [n, nc] :
       {std::pair{20, 20}, std::pair{20, 5}, std::pair{7, 1}, std::pair{1, 1}}) {
    const PredictionConfig cfg = Config(LinearizationMode::kPaper, n, nc);
    ASSERT_TRUE(cfg.Validate().ok());
    Predictor pred(cfg);
    const Vector6d x0 = SomeState();
    // The nominal inputs, disturbance and current are ignored in paper mode:
    // an empty nominal vector must be accepted.
    pred.Build(x0, {}, Vector2d(3e4, -2e4), Vector2d(0.5, 0.5));
    ASSERT_EQ(pred.H().rows(), 3 * n);
    ASSERT_EQ(pred.H().cols(), 2 * nc);
    ASSERT_EQ(pred.b().size(), 3 * n);
    // b is the free response (v = 0).
    ExpectPredictionNear(
        pred.b(), SimulateEq7(cfg.ship, x0, cfg.sample_time_s, VectorXd::Zero(2 * nc), n, nc),
        1e-12, "b");
    for (int trial = 0; trial < 5; ++trial) {
      const VectorXd v = RandomInputs(rng, nc);
      ExpectPredictionNear(pred.H() * v + pred.b(),
                           SimulateEq7(cfg.ship, x0, cfg.sample_time_s, v, n, nc), 1e-11,
                           "H v + b");
    }
  }
}

// ---------------------------------------------------------------------------
// kPaperJacobian

// The frozen Euler step of the linearisation at x_k, simulated directly:
// x_{i+1} = x_i + Ta (f(x_k) + A_c (x_i - x_k) + B u_i), f and A_c at x_k
// with the disturbance and current.
VectorXd SimulateFrozenJacobian(const ShipParams& p, const Vector6d& x0, double ta,
                                const VectorXd& v, int n, int nc, const Vector2d& d,
                                const Vector2d& current) {
  const ShipJacobians jac = ShipDynamicsJacobians(p, x0);
  const Vector6d f0 = ShipDynamics(p, x0, Vector2d::Zero(), d, current);
  VectorXd y(3 * n);
  Vector6d x = x0;
  for (int i = 0; i < n; ++i) {
    x = x + ta * (f0 + jac.A * (x - x0) + jac.B * InputAt(v, i, nc));
    y.segment<3>(3 * i) = x.head<3>();
  }
  return y;
}

TEST(PredictionTest, PaperJacobianModeIsTheFrozenEulerStepOfTheLinearisation) {
  std::mt19937_64 rng(4);
  const Vector2d d(3e4, -2e4), current(0.4, -0.3);
  for (const auto& [n, nc] : {std::pair{20, 5}, std::pair{20, 1}, std::pair{1, 1}}) {
    const PredictionConfig cfg = Config(LinearizationMode::kPaperJacobian, n, nc);
    ASSERT_TRUE(cfg.Validate().ok());
    Predictor pred(cfg);
    const Vector6d x0 = SomeState();
    // No nominal inputs are needed: the model is frozen at x_k.
    pred.Build(x0, {}, d, current);
    for (int trial = 0; trial < 5; ++trial) {
      const VectorXd v = RandomInputs(rng, nc);
      ExpectPredictionNear(
          pred.H() * v + pred.b(),
          SimulateFrozenJacobian(cfg.ship, x0, cfg.sample_time_s, v, n, nc, d, current), 1e-11,
          "H v + b");
    }
  }
}

// Linearised at x_k, the first step is the nonlinear model's own Euler step
// for any input: the affine term is kept (kPaper's A(x_k) x_k equals f(x_k, 0)
// too, but only without disturbance and current, and its later steps differ).
TEST(PredictionTest, PaperJacobianModeFirstStepIsTheNonlinearEulerStep) {
  std::mt19937_64 rng(5);
  const Vector2d d(-2e4, 5e4), current(0.3, 0.2);
  const PredictionConfig cfg = Config(LinearizationMode::kPaperJacobian, 10, 3);
  Predictor pred(cfg);
  const Vector6d x0 = SomeState();
  pred.Build(x0, {}, d, current);
  for (int trial = 0; trial < 5; ++trial) {
    const VectorXd v = RandomInputs(rng, 3);
    const Vector6d x1 =
        x0 + cfg.sample_time_s * ShipDynamics(cfg.ship, x0, v.head<2>(), d, current);
    const VectorXd y = pred.H() * v + pred.b();
    for (int c = 0; c < 3; ++c) {
      EXPECT_NEAR(y[c], x1[c], 1e-9 * (1 + std::abs(x1[c]))) << "component " << c;
    }
  }
}

// The paper's condensed form, eq. 16-17, from the augmented model of eq. 8
// with explicit powers of A_bar:
//   z_0 = [x_k; u_{k-1}],  y_{k+i} = C_bar A_bar^i z_0 + sum_{j<i} C_bar A_bar^{i-1-j} B_bar du_j.
// Increments after the control horizon are zero.
void PaperIncrementForm(const AugmentedModel& m, const Vector6d& x0, const Vector2d& u_prev, int n,
                        int nc, MatrixXd* hp, VectorXd* bp) {
  Eigen::Matrix<double, 8, 1> z0;
  z0 << x0, u_prev;
  std::vector<Eigen::Matrix<double, 8, 8>> pow(n + 1);
  pow[0].setIdentity();
  for (int i = 1; i <= n; ++i) pow[i] = pow[i - 1] * m.A_bar;
  hp->setZero(3 * n, 2 * nc);
  bp->resize(3 * n);
  for (int i = 1; i <= n; ++i) {
    bp->segment<3>(3 * (i - 1)) = m.C_bar * pow[i] * z0;
    for (int j = 0; j < std::min(i, nc); ++j) {
      hp->block<3, 2>(3 * (i - 1), 2 * j) = m.C_bar * pow[i - 1 - j] * m.B_bar;
    }
  }
}

TEST(PredictionTest, AugmentedModelHasTheStructureOfEq8) {
  const ShipParams p;
  const Vector6d x = SomeState();
  const double ta = 0.5;
  const AugmentedModel m = PaperAugmentedModel(p, x, ta);
  EXPECT_TRUE(
      (m.A_bar.topLeftCorner<6, 6>().isApprox(Matrix6d::Identity() + ta * BilinearA(p, x))));
  EXPECT_TRUE((m.A_bar.topRightCorner<6, 2>().isApprox(ta * InputMatrixB(p))));
  EXPECT_EQ((m.A_bar.bottomLeftCorner<2, 6>().norm()), 0.0);
  EXPECT_EQ((m.A_bar.bottomRightCorner<2, 2>()), Eigen::Matrix2d::Identity());
  EXPECT_TRUE(m.B_bar.topRows<6>().isApprox(ta * InputMatrixB(p)));
  EXPECT_EQ(m.B_bar.bottomRows<2>(), Eigen::Matrix2d::Identity());
  Eigen::Matrix<double, 3, 8> c = Eigen::Matrix<double, 3, 8>::Zero();
  c.leftCols<3>().setIdentity();
  EXPECT_EQ(m.C_bar, c);
}

TEST(PredictionTest, PaperModeEqualsTheAugmentedIncrementForm) {
  std::mt19937_64 rng(2);
  const Vector6d x0 = SomeState();
  const Vector2d u_prev(8.6e4, -3e4);
  for (const auto& [n, nc] : {std::pair{20, 20}, std::pair{20, 6}, std::pair{12, 1}}) {
    const PredictionConfig cfg = Config(LinearizationMode::kPaper, n, nc);
    Predictor pred(cfg);
    pred.Build(x0, {}, Vector2d::Zero(), Vector2d::Zero());
    MatrixXd hp;
    VectorXd bp;
    PaperIncrementForm(PaperAugmentedModel(cfg.ship, x0, cfg.sample_time_s), x0, u_prev, n, nc, &hp,
                       &bp);
    for (int trial = 0; trial < 5; ++trial) {
      // Increments of up to +-0.4e5 per step; v = u_{k-1} + L p.
      VectorXd pinc(2 * nc);
      std::uniform_real_distribution<double> du(-4e4, 4e4);
      for (int i = 0; i < 2 * nc; ++i) pinc[i] = du(rng);
      VectorXd v(2 * nc);
      Vector2d acc = u_prev;
      for (int j = 0; j < nc; ++j) {
        acc += pinc.segment<2>(2 * j);
        v.segment<2>(2 * j) = acc;
      }
      ExpectPredictionNear(pred.H() * v + pred.b(), hp * pinc + bp, 1e-11,
                           "absolute form vs increment form");
    }
    // The same as matrices: H_p = H L and b_p = b + H (1 (x) u_{k-1}).
    MatrixXd l = MatrixXd::Zero(2 * nc, 2 * nc);
    for (int i = 0; i < nc; ++i) {
      for (int j = 0; j <= i; ++j) l.block<2, 2>(2 * i, 2 * j).setIdentity();
    }
    VectorXd up(2 * nc);
    for (int j = 0; j < nc; ++j) up.segment<2>(2 * j) = u_prev;
    EXPECT_TRUE((pred.H() * l).isApprox(hp, 1e-12)) << "H L != H_p";
    ExpectPredictionNear(pred.b() + pred.H() * up, bp, 1e-12, "b_p");
  }
}

// ---------------------------------------------------------------------------
// kLtv

// Nominal inputs: a surge ramp and a yaw moment that changes sign, so that
// the nominal trajectory turns.
std::vector<Vector2d> NominalInputs(int n, int nc) {
  std::vector<Vector2d> u(n);
  for (int i = 0; i < n; ++i) {
    const int j = std::min(i, nc - 1);  // held after Nc, like the prediction
    u[i] = Vector2d(9e4 + 2e3 * j, 1.5e5 * std::cos(0.3 * j));
  }
  return u;
}

VectorXd Stack(const std::vector<Vector2d>& u, int nc) {
  VectorXd v(2 * nc);
  for (int j = 0; j < nc; ++j) v.segment<2>(2 * j) = u[j];
  return v;
}

// RK4 rollout of the held inputs of v; outputs y_1..y_N (with `course`, the
// third output of each is the course over ground).
VectorXd Rollout(const PredictionConfig& cfg, const Vector6d& x0, const VectorXd& v,
                 const Vector2d& d, const Vector2d& current, bool course = false) {
  const int n = cfg.horizon, nc = cfg.control_horizon;
  VectorXd y(3 * n);
  Vector6d x = x0;
  for (int i = 0; i < n; ++i) {
    x = Rk4Step(cfg.ship, x, InputAt(v, i, nc), d, current, cfg.sample_time_s, cfg.rk4_substeps);
    y.segment<3>(3 * i) = x.head<3>();
    if (course) {
      y[3 * i + 2] += CourseMinusHeading(x.tail<3>(), x[kPsi], current, cfg.course_fade_speed_mps);
    }
  }
  return y;
}

TEST(PredictionTest, LtvModeIsExactAtTheNominalInputs) {
  const Vector2d d(1.5e4, -2e4), current(0.4, -0.3);
  for (const auto& [n, nc, sub] :
       {std::tuple{20, 20, 1}, std::tuple{20, 4, 2}, std::tuple{30, 1, 1}}) {
    PredictionConfig cfg = Config(LinearizationMode::kLtv, n, nc);
    cfg.rk4_substeps = sub;
    Predictor pred(cfg);
    const Vector6d x0 = SomeState();
    const std::vector<Vector2d> unom = NominalInputs(n, nc);
    pred.Build(x0, unom, d, current);
    const VectorXd vnom = Stack(unom, nc);
    const VectorXd rollout = Rollout(cfg, x0, vnom, d, current);
    ExpectPredictionNear(pred.H() * vnom + pred.b(), rollout, 1e-11, "Y(v_nom)");
    // The nominal states are the rollout.
    ASSERT_EQ(pred.nominal_states().size(), static_cast<size_t>(n + 1));
    EXPECT_EQ(pred.nominal_states()[0], x0);
    for (int i = 1; i <= n; ++i) {
      for (int c = 0; c < 3; ++c) {
        EXPECT_NEAR(pred.nominal_states()[i][c], rollout[3 * (i - 1) + c],
                    1e-11 * (1 + std::abs(rollout[3 * (i - 1) + c])));
      }
    }
  }
}

TEST(PredictionTest, LtvModeErrorIsSecondOrderInTheInputPerturbation) {
  const int n = 20, nc = 20;
  PredictionConfig cfg = Config(LinearizationMode::kLtv, n, nc);
  Predictor pred(cfg);
  const Vector6d x0 = SomeState();
  const Vector2d d(1e4, 1e4), current(0.2, 0.1);
  const std::vector<Vector2d> unom = NominalInputs(n, nc);
  pred.Build(x0, unom, d, current);
  const VectorXd vnom = Stack(unom, nc);
  std::mt19937_64 rng(3);
  for (int trial = 0; trial < 4; ++trial) {
    VectorXd dir(2 * nc);
    std::uniform_real_distribution<double> unit(-1.0, 1.0);
    for (int j = 0; j < nc; ++j) dir.segment<2>(2 * j) = Vector2d(5e4 * unit(rng), 8e4 * unit(rng));
    double prev = 0;
    for (double scale : {1.0, 0.5, 0.25}) {
      const VectorXd v = vnom + scale * dir;
      const VectorXd lin = pred.H() * v + pred.b();
      const VectorXd truth = Rollout(cfg, x0, v, d, current);
      const double err = (lin - truth).norm();
      // The linear part is right: the error is far below the response itself.
      EXPECT_LT(err, 0.05 * (truth - Rollout(cfg, x0, vnom, d, current)).norm()) << scale;
      if (prev > 0) {
        // Halving the perturbation quarters the error.
        EXPECT_NEAR(prev / err, 4.0, 0.6) << "trial " << trial << " scale " << scale;
      }
      prev = err;
    }
  }
}

TEST(PredictionTest, CourseMinusHeadingIsTheDirectionOfTheVelocityOverGround) {
  const double fade = kDefaultCourseFadeSpeedMps;
  const Vector3d nu(3.2, -0.4, 0.01);
  EXPECT_DOUBLE_EQ(CourseMinusHeading(nu, 0.7, Vector2d::Zero(), fade), std::atan2(-0.4, 3.2));
  EXPECT_EQ(CourseMinusHeading(Vector3d(2, 0, 0.1), 1.0, Vector2d::Zero(), fade), 0.0);
  for (const double psi : {-2.5, 0.0, 0.4, 3.0}) {
    const Vector2d current(0.6, -0.9);
    // Earth-fixed velocity J(psi) nu + current: its direction less the heading.
    const Vector2d ground(std::cos(psi) * nu[0] - std::sin(psi) * nu[1] + current[0],
                          std::sin(psi) * nu[0] + std::cos(psi) * nu[1] + current[1]);
    const double direction =
        std::remainder(std::atan2(ground[1], ground[0]) - psi, 2 * std::numbers::pi);
    EXPECT_NEAR(CourseMinusHeading(nu, psi, current, fade), direction, 1e-14) << psi;
  }
}

// Towards rest it fades to 0 (half of the angle half-way through the fade),
// and astern it is 0: the heading is weighed there, not a direction of
// motion that a small sway speed would swing towards 90 deg. The fade is the
// given speed's: a hull 100x as long, at its Froude-similar speeds (10x),
// fades alike.
TEST(PredictionTest, CourseMinusHeadingFadesBelowTheFadeSpeed) {
  // The paper's ship's fade: exactly 0.2 .. 0.6 m/s.
  EXPECT_EQ(kCourseFadeStartFraction * kDefaultCourseFadeSpeedMps, 0.2);
  for (const double fade : {kDefaultCourseFadeSpeedMps, 10 * kDefaultCourseFadeSpeedMps}) {
    const double start = kCourseFadeStartFraction * fade, v = 0.1 * start;
    const double mid = 0.5 * (start + fade);
    const Vector2d still = Vector2d::Zero();
    EXPECT_NEAR(CourseMinusHeading(Vector3d(mid, v, 0), 0, still, fade), 0.5 * std::atan2(v, mid),
                1e-15)
        << fade;
    EXPECT_EQ(CourseMinusHeading(Vector3d(start, 4 * v, 0), 0.3, still, fade), 0.0) << fade;
    EXPECT_EQ(CourseMinusHeading(Vector3d(0, 4 * v, 0), 0.3, still, fade), 0.0) << fade;
    EXPECT_EQ(CourseMinusHeading(Vector3d(-1, v, 0), 0, still, fade), 0.0) << fade;
    EXPECT_DOUBLE_EQ(CourseMinusHeading(Vector3d(fade, v, 0), 0, still, fade), std::atan2(v, fade))
        << fade;
  }
  // Similar hulls: the angle at u, v with fade F is the angle at 10u, 10v with 10F.
  const Vector3d slow(0.35, 0.02, 0);
  EXPECT_NEAR(CourseMinusHeading(slow, 0, Vector2d::Zero(), 0.6),
              CourseMinusHeading(10 * slow, 0, Vector2d::Zero(), 6.0), 1e-14);
}

// With course_output the third output is the course over ground: exact at
// the nominal inputs, and its rows are the derivative of the rolled-out
// course (central differences) under way, slow in a current (inside the
// fade) and on the full model; the position rows are those without it.
TEST(PredictionTest, TheCourseOutputIsTheLinearisedCourseOverGround) {
  const int n = 12, nc = 4;
  ShipParams full;
  full.m23 = 2e5;
  full.d23 = 1e4;
  full.d32 = 5e3;
  full.dv_quad = 1e4;
  ASSERT_TRUE(full.Validate().ok());
  Vector6d slow = SomeState();
  slow[kU] = 0.3;  // with the current's share, in the fade
  slow[kV] = 0.03;
  struct Case {
    const char* what;
    ShipParams ship;
    Vector6d x0;
    Vector2d current;
    double surge_scale;  // of the nominal inputs (the disturbance adds 1e4 N)
  };
  const Case cases[] = {{"under way", ShipParams{}, SomeState(), Vector2d(0.5, -0.7), 1.0},
                        {"slow", ShipParams{}, slow, Vector2d(0.1, 0.15), -0.015},
                        {"full model", full, SomeState(), Vector2d(-0.3, 0.2), 1.0}};
  for (const Case& c : cases) {
    PredictionConfig cfg = Config(LinearizationMode::kLtv, n, nc);
    cfg.ship = c.ship;
    cfg.course_output = true;
    Predictor pred(cfg);
    const Vector2d d(1e4, -1e4);
    std::vector<Vector2d> unom = NominalInputs(n, nc);
    for (Vector2d& u : unom) u[0] *= c.surge_scale;
    pred.Build(c.x0, unom, d, c.current);
    if (std::string(c.what) == "slow") {
      for (const Vector6d& x : pred.nominal_states()) {
        const double ug =
            x[kU] + std::cos(x[kPsi]) * c.current[0] + std::sin(x[kPsi]) * c.current[1];
        ASSERT_GT(ug, kCourseFadeStartFraction * cfg.course_fade_speed_mps);
        ASSERT_LT(ug, cfg.course_fade_speed_mps);
      }
    }
    const VectorXd vnom = Stack(unom, nc);
    const VectorXd at_nominal = Rollout(cfg, c.x0, vnom, d, c.current, /*course=*/true);
    ExpectPredictionNear(pred.H() * vnom + pred.b(), at_nominal, 1e-11, c.what);
    for (int j = 0; j < 2 * nc; ++j) {
      const double h = 1.0;  // N or N m, against inputs of 1e3-1e5
      VectorXd up = vnom, down = vnom;
      up[j] += h;
      down[j] -= h;
      const VectorXd fd = (Rollout(cfg, c.x0, up, d, c.current, true) -
                           Rollout(cfg, c.x0, down, d, c.current, true)) /
                          (2 * h);
      for (int i = 0; i < n; ++i) {
        const double want = fd[3 * i + 2], got = pred.H()(3 * i + 2, j);
        EXPECT_NEAR(got, want, 1e-5 * std::abs(want) + 1e-12)
            << c.what << ": course row " << i << ", input " << j;
      }
    }
    // The heading it replaced is kept for the reply's predicted poses.
    PredictionConfig plain_cfg = cfg;
    plain_cfg.course_output = false;
    Predictor plain(plain_cfg);
    plain.Build(c.x0, unom, d, c.current);
    for (int i = 0; i < n; ++i) {
      EXPECT_EQ(pred.H().middleRows(3 * i, 2), plain.H().middleRows(3 * i, 2)) << i;
      EXPECT_EQ(pred.b().segment<2>(3 * i), plain.b().segment<2>(3 * i)) << i;
      EXPECT_EQ(pred.heading_rows().row(i), plain.H().row(3 * i + 2)) << i;
      EXPECT_EQ(pred.heading_offsets()[i], plain.b()[3 * i + 2]) << i;
    }
  }
}

TEST(PredictionTest, TheFrozenModesIgnoreTheCourseOutput) {
  for (const LinearizationMode mode :
       {LinearizationMode::kPaper, LinearizationMode::kPaperJacobian}) {
    PredictionConfig with = Config(mode, 10, 3), without = with;
    with.course_output = true;
    Predictor a(with), b(without);
    const std::vector<Vector2d> unom = NominalInputs(10, 3);
    a.Build(SomeState(), unom, Vector2d(1e4, 0), Vector2d(0.3, 0.2));
    b.Build(SomeState(), unom, Vector2d(1e4, 0), Vector2d(0.3, 0.2));
    EXPECT_EQ(a.H(), b.H());
    EXPECT_EQ(a.b(), b.b());
  }
}

TEST(PredictionTest, LtvModeFollowsTheHeadingIntoThePosition) {
  // Unlike eq. 7 frozen at x_k, the LTV sensitivity of the lateral position
  // to the yaw moment includes d(J(psi) nu)/d psi: at 4 m/s a yaw moment
  // moves the ship sideways within the horizon, several times more than the
  // paper's model predicts through the r -> v coupling (docs/design.md, "Prediction").
  const int n = 20, nc = 20;
  Vector6d x0 = Vector6d::Zero();
  x0[kU] = 4.0;
  const std::vector<Vector2d> unom(n, Vector2d(8.6e4, 0.0));
  Predictor ltv(Config(LinearizationMode::kLtv, n, nc));
  ltv.Build(x0, unom, Vector2d::Zero(), Vector2d::Zero());
  Predictor paper(Config(LinearizationMode::kPaper, n, nc));
  paper.Build(x0, unom, Vector2d::Zero(), Vector2d::Zero());
  // d y_N / d tau_r,0.
  const double ltv_sens = ltv.H()(3 * (n - 1) + 1, 1);
  const double paper_sens = paper.H()(3 * (n - 1) + 1, 1);
  EXPECT_GT(std::abs(ltv_sens), 5 * std::abs(paper_sens));
  // The paper's model moves the ship the other way (sway from r).
  EXPECT_LT(paper_sens, 0.0);
  EXPECT_GT(ltv_sens, 0.0);  // a positive yaw moment turns to starboard: +y in NED
  // kPaperJacobian, frozen at x_k like kPaper, sees it too: the Jacobian has
  // d(J(psi) nu)/d psi. Euler instead of RK4, frozen instead of along the
  // plan: close to the LTV sensitivity, not equal.
  Predictor jacobian(Config(LinearizationMode::kPaperJacobian, n, nc));
  jacobian.Build(x0, {}, Vector2d::Zero(), Vector2d::Zero());
  const double jacobian_sens = jacobian.H()(3 * (n - 1) + 1, 1);
  EXPECT_GT(jacobian_sens, 0.0);
  EXPECT_NEAR(jacobian_sens, ltv_sens, 0.2 * ltv_sens);
}

// ---------------------------------------------------------------------------
// Control horizon, causality and sizes

TEST(PredictionTest, InputsAfterTheControlHorizonAreHeld) {
  const int n = 15, nc = 4;
  for (LinearizationMode mode : {LinearizationMode::kPaper, LinearizationMode::kLtv}) {
    const PredictionConfig cfg = Config(mode, n, nc);
    Predictor pred(cfg);
    const Vector6d x0 = SomeState();
    const std::vector<Vector2d> unom = NominalInputs(n, nc);
    pred.Build(x0, unom, Vector2d::Zero(), Vector2d::Zero());
    // Causality: stage i (y_{k+i+1}) does not depend on u_{k+j}, j > i.
    for (int i = 0; i < n; ++i) {
      for (int j = i + 1; j < nc; ++j) {
        EXPECT_EQ((pred.H().block<3, 2>(3 * i, 2 * j).norm()), 0.0)
            << "stage " << i << " block " << j;
      }
    }
    // Changing only the last free input changes stages >= Nc-1 and, in
    // paper mode, exactly as the eq. 7 simulation with that input held.
    const VectorXd v0 = Stack(unom, nc);
    VectorXd v1 = v0;
    v1.segment<2>(2 * (nc - 1)) += Vector2d(3e4, -5e4);
    const VectorXd dy = pred.H() * (v1 - v0);
    EXPECT_EQ(dy.head(3 * (nc - 1)).norm(), 0.0);
    EXPECT_GT(dy.tail(3).norm(), 0.0);
    if (mode == LinearizationMode::kPaper) {
      ExpectPredictionNear(dy,
                           SimulateEq7(cfg.ship, x0, cfg.sample_time_s, v1, n, nc) -
                               SimulateEq7(cfg.ship, x0, cfg.sample_time_s, v0, n, nc),
                           1e-10, "held input response");
    } else {
      // Exact at the (held) nominal.
      ExpectPredictionNear(pred.H() * v0 + pred.b(),
                           Rollout(cfg, x0, v0, Vector2d::Zero(), Vector2d::Zero()), 1e-11,
                           "held nominal rollout");
    }
  }
}

TEST(PredictionTest, EveryHorizonFrom1To200Builds) {
  const Vector6d x0 = SomeState();
  for (LinearizationMode mode :
       {LinearizationMode::kLtv, LinearizationMode::kPaper, LinearizationMode::kPaperJacobian}) {
    for (int n = 1; n <= 200; ++n) {
      // Every N with Nc = N; other control horizons for a sample of N.
      std::vector<int> ncs = {n};
      if (n % 7 == 1) ncs.insert(ncs.end(), {1, (n + 1) / 2});
      for (int nc : ncs) {
        const PredictionConfig cfg = Config(mode, n, nc);
        ASSERT_TRUE(cfg.Validate().ok()) << n << " " << nc;
        Predictor pred(cfg);
        pred.Build(x0, std::vector<Vector2d>(n, Vector2d(8.6e4, 1e4)), Vector2d::Zero(),
                   Vector2d::Zero());
        ASSERT_EQ(pred.H().rows(), 3 * n);
        ASSERT_EQ(pred.H().cols(), 2 * nc);
        ASSERT_EQ(pred.b().size(), 3 * n);
        ASSERT_TRUE(pred.H().allFinite()) << n;
        ASSERT_TRUE(pred.b().allFinite()) << n;
        // The first input acts on the outputs: within one RK4 step in ltv
        // mode; from the second stage in paper mode (Euler: positions lag
        // the input by one sample).
        if (mode == LinearizationMode::kLtv) {
          ASSERT_GT((pred.H().block<3, 2>(0, 0).norm()), 0.0) << n;
        } else {
          ASSERT_EQ((pred.H().block<3, 2>(0, 0).norm()), 0.0) << n;
          if (n >= 2) {
            ASSERT_GT((pred.H().block<3, 2>(3, 0).norm()), 0.0) << n;
          }
        }
      }
    }
  }
}

TEST(PredictionTest, ConfigValidation) {
  PredictionConfig c;
  EXPECT_TRUE(c.Validate().ok());
  EXPECT_EQ(c.horizon, 20);
  EXPECT_EQ(c.control_horizon, 20);
  EXPECT_EQ(c.sample_time_s, 0.5);
  EXPECT_EQ(c.mode, LinearizationMode::kLtv);
  auto bad = [](auto edit) {
    PredictionConfig c;
    edit(c);
    return c.Validate().code() == absl::StatusCode::kInvalidArgument;
  };
  EXPECT_TRUE(bad([](PredictionConfig& c) { c.horizon = 0; }));
  EXPECT_TRUE(bad([](PredictionConfig& c) {
    c.horizon = 201;
    c.control_horizon = 1;
  }));
  EXPECT_TRUE(bad([](PredictionConfig& c) { c.control_horizon = 0; }));
  EXPECT_TRUE(bad([](PredictionConfig& c) { c.control_horizon = 21; }));
  EXPECT_TRUE(bad([](PredictionConfig& c) { c.sample_time_s = 0; }));
  EXPECT_TRUE(bad([](PredictionConfig& c) { c.sample_time_s = std::nan(""); }));
  EXPECT_TRUE(bad([](PredictionConfig& c) { c.rk4_substeps = 0; }));
  EXPECT_TRUE(bad([](PredictionConfig& c) { c.ship.m22 = -1; }));
}

}  // namespace
}  // namespace shipctl::control
