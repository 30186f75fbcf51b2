#include "config/parameters.h"

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <vector>

#include "absl/strings/match.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_join.h"
#include "absl/strings/str_replace.h"
#include "absl/strings/str_split.h"
#include "config/config_convert.h"
#include "control/discretization.h"
#include "control/limits.h"
#include "control/prediction.h"
#include "control/qp_solver.h"
#include "google/protobuf/descriptor.h"
#include "google/protobuf/message.h"

namespace shipctl {
namespace {

using google::protobuf::FieldDescriptor;
using google::protobuf::Message;
using google::protobuf::Reflection;

constexpr double kDefaultPositionGateM = 4.0;
constexpr double kDefaultHeadingGateDeg = 30.0;

double MaxAbs(const v1::Input& lo, const v1::Input& hi, bool surge) {
  return surge ? std::max(std::abs(lo.surge_n()), std::abs(hi.surge_n()))
               : std::max(std::abs(lo.yaw_nm()), std::abs(hi.yaw_nm()));
}
bool Ekf(const v1::ControllerConfig& c) { return c.observer() == v1::OBSERVER_KIND_EKF; }

// The paper's ship (Table 1, and the notes' reading of its bounds): the
// table's defaults of ship.* and bounds.*, and the vessel that the defaults
// sized by the vessel are given for.
constexpr double kPaperM11 = 120e3, kPaperM22 = 177.9e3, kPaperM33 = 636e5;
constexpr double kPaperD11 = 215e2, kPaperD22 = 177e3, kPaperD33 = 802e4;
constexpr double kPaperSurgeBound = 2e5, kPaperYawBound = 3e5;

// The vessel's figures that scale the defaults (bounds and ship are above
// every reader in the table, so they are filled and checked).
double SurgeBound(const v1::ControllerConfig& c) {
  return MaxAbs(c.bounds().min(), c.bounds().max(), true);
}
double YawBound(const v1::ControllerConfig& c) {
  return MaxAbs(c.bounds().min(), c.bounds().max(), false);
}
// `paper_value` (the default at the paper's ship) scaled by the ratio of a
// vessel figure to the paper ship's: the ratio of two identical expressions
// is exactly 1, so the paper's ship gets exactly `paper_value`.
double Scaled(double paper_value, double vessel, double paper) {
  return paper_value * (vessel / paper);
}
// The square root of the ratio of a damping time constant (m / d) to the
// paper ship's: a random walk's sigma per sqrt(s) scales with it.
double RootTime(double m, double d, double paper_m, double paper_d) {
  return std::sqrt((m / d) / (paper_m / paper_d));
}

// An EKF noise figure: with the EKF, within kMaxEkfSigmaFactor of its
// default both ways (its square and the filter's covariance products stay
// far from overflow and underflow).
constexpr Parameter EkfSigma(absl::string_view path, absl::string_view unit, double def,
                             absl::string_view doc) {
  return {.path = path,
          .unit = unit,
          .default_value = def,
          .default_factor = kMaxEkfSigmaFactor,
          .range_with_ekf_only = true,
          .doc = doc};
}
// The same for a default sized by the vessel (the range follows it).
constexpr Parameter EkfSigma(absl::string_view path, absl::string_view unit,
                             double (*derive)(const v1::ControllerConfig&), absl::string_view rule,
                             absl::string_view doc) {
  return {.path = path,
          .unit = unit,
          .derive = derive,
          .rule = rule,
          .default_factor = kMaxEkfSigmaFactor,
          .range_with_ekf_only = true,
          .doc = doc};
}

// The input-increment weight at the paper's ship, per (1e5 N)^2 and (1e5 N
// m)^2; on another vessel it scales per the square of its bounds. Small: with
// the course in the objective (mpc.drift_angle_reference) the hull tracks
// best with its inputs nearly free to move, on exact and on noisy poses alike
// (0.1, the former default, leaves 1.98x, 1.57x and 3.1x the position error
// on the paper's, the Otter's and the supply vessel's circles; below 0.001
// the paper's ship does worse again: 0.0182 m at 1e-4 against 0.0068 m).
constexpr double kInputWeightAtPaperShip = 0.001;

// A position error weighs per the square of the vessel's size (its radius
// of gyration sqrt(m33 / m11); 1 / m^2 at the paper's ship, 23 m): an error
// of one radius weighs the same on any vessel.
// (Capped at the range's 1e8: a radius that small is refused by the rules
// across fields, which name the ship, after the table.)
double PositionWeight(const v1::ControllerConfig& c) {
  return std::min(1e8, Scaled(1.0, kPaperM33 / kPaperM11, c.ship().m33_kgm2() / c.ship().m11_kg()));
}

// The table. Enum defaults are their value numbers, bools 1/0.
const Parameter kParameters[] = {
    {.path = "kind",
     .default_value = v1::CONTROLLER_KIND_MPC,
     .doc = "Controller: MPC (bilinear / LTV model predictive control) or LOS_PID "
            "(line-of-sight guidance + PID baseline)."},
    // The controller's nominal model (paper Table 1).
    {.path = "ship.m11_kg",
     .symbol = "m11",
     .unit = "kg",
     .unset = Unset::kAllOrNone,
     .default_value = kPaperM11,
     .min = kMinMassKg,
     .max = kMaxMassKg,
     .doc = "Surge mass, added mass included."},
    {.path = "ship.m22_kg",
     .symbol = "m22",
     .unit = "kg",
     .unset = Unset::kAllOrNone,
     .default_value = kPaperM22,
     .min = kMinMassKg,
     .max = kMaxMassKg,
     .doc = "Sway mass, added mass included."},
    {.path = "ship.m33_kgm2",
     .symbol = "m33",
     .unit = "kg m^2",
     .unset = Unset::kAllOrNone,
     .default_value = kPaperM33,
     .min_open = true,
     .doc = "Yaw moment of inertia, added inertia included."},
    {.path = "ship.d11_kgps",
     .symbol = "d11",
     .unit = "kg/s",
     .unset = Unset::kAllOrNone,
     .default_value = kPaperD11,
     .min_open = true,
     .doc = "Linear surge damping."},
    {.path = "ship.d22_kgps",
     .symbol = "d22",
     .unit = "kg/s",
     .unset = Unset::kAllOrNone,
     .default_value = kPaperD22,
     .min_open = true,
     .doc = "Linear sway damping."},
    {.path = "ship.d33_kgm2ps",
     .symbol = "d33",
     .unit = "kg m^2/s",
     .unset = Unset::kAllOrNone,
     .default_value = kPaperD33,
     .min_open = true,
     .doc = "Linear yaw damping."},
    // The full model's terms (0: none; all 0 is the paper's diagonal model).
    {.path = "ship.m23_kgm",
     .symbol = "m23",
     .unit = "kg m",
     .unset = Unset::kNever,
     .min = -kUnbounded,
     .doc = "Sway-yaw added mass (M symmetric); m23^2 < m22 m33."},
    {.path = "ship.d23_kgmps",
     .symbol = "d23",
     .unit = "kg m/s",
     .unset = Unset::kNever,
     .min = -kUnbounded,
     .doc = "Sway damping from the yaw rate."},
    {.path = "ship.d32_kgmps",
     .symbol = "d32",
     .unit = "kg m/s",
     .unset = Unset::kNever,
     .min = -kUnbounded,
     .doc = "Yaw damping from the sway speed."},
    {.path = "ship.du_quad_kgpm",
     .unit = "kg/m",
     .unset = Unset::kNever,
     .doc = "Quadratic surge damping, on |u| u."},
    {.path = "ship.dv_quad_kgpm",
     .unit = "kg/m",
     .unset = Unset::kNever,
     .doc = "Quadratic sway damping, on |v| v."},
    {.path = "ship.dr_quad_kgm2",
     .unit = "kg m^2",
     .unset = Unset::kNever,
     .doc = "Quadratic yaw damping, on |r| r."},
    {.path = "sample_time_s",
     .symbol = "Ta",
     .unit = "s",
     .default_value = control::kDefaultSampleTimeS,
     .min = control::kMinSampleTimeS,
     .max = control::kMaxSampleTimeS,
     .doc = "Sample time of the controller: the step interval and the prediction's stage."},
    {.path = "max_step_gap_s",
     .unit = "s",
     .derive =
         [](const v1::ControllerConfig& c) { return std::max(60.0, 4.0 * c.sample_time_s()); },
     .rule = "max(60, 4 x sample_time_s)",
     .max = control::kMaxIntegrationSpanS,
     .min_field = "sample_time_s",
     .doc = "Largest accepted t_s gap between consecutive steps; a step further ahead is "
            "refused (the estimates and the plan are stale by then)."},
    // Bounds on the applied input (the notes' reading of Table 1).
    {.path = "bounds.min.surge_n",
     .unit = "N",
     .unset = Unset::kAllZero,
     .default_value = -kPaperSurgeBound,
     .min = -kUnbounded,
     .doc = "Lower bound of the surge force tau_u."},
    {.path = "bounds.min.yaw_nm",
     .unit = "N m",
     .unset = Unset::kAllZero,
     .default_value = -kPaperYawBound,
     .min = -kUnbounded,
     .doc = "Lower bound of the yaw moment tau_r."},
    {.path = "bounds.max.surge_n",
     .unit = "N",
     .unset = Unset::kAllZero,
     .default_value = kPaperSurgeBound,
     .min = -kUnbounded,
     .doc = "Upper bound of the surge force tau_u."},
    {.path = "bounds.max.yaw_nm",
     .unit = "N m",
     .unset = Unset::kAllZero,
     .default_value = kPaperYawBound,
     .min = -kUnbounded,
     .doc = "Upper bound of the yaw moment tau_r."},
    // MPC.
    {.path = "mpc.horizon",
     .symbol = "N",
     .unit = "samples",
     .default_value = 20,
     .min = 1,
     .max = control::kMaxHorizon,
     .doc = "Prediction horizon."},
    {.path = "mpc.control_horizon",
     .symbol = "Nc",
     .unit = "samples",
     .derive = [](const v1::ControllerConfig& c) { return double(c.mpc().horizon()); },
     .rule = "mpc.horizon",
     .min = 1,
     .max = control::kMaxHorizon,
     .doc = "Control horizon, at most mpc.horizon; inputs beyond it repeat the last one. "
            "Nc = 1 is the paper's GA set-up."},
    {.path = "mpc.q.x",
     .symbol = "Q",
     .unit = "1/m^2",
     .unset = Unset::kMessageAbsent,
     .derive = PositionWeight,
     .rule = "1 x (636e5 / 120e3 m^2) / (ship.m33_kgm2 / ship.m11_kg)",
     .max = 1e8,
     .doc = "Output weight on the north error, per stage (eq. 18); Q not all zero."},
    {.path = "mpc.q.y",
     .symbol = "Q",
     .unit = "1/m^2",
     .unset = Unset::kMessageAbsent,
     .derive = PositionWeight,
     .rule = "1 x (636e5 / 120e3 m^2) / (ship.m33_kgm2 / ship.m11_kg)",
     .max = 1e8,
     .doc = "Output weight on the east error, per stage."},
    {.path = "mpc.q.psi",
     .symbol = "Q",
     .unit = "1/rad^2",
     .unset = Unset::kMessageAbsent,
     .default_value = 100,
     .max = 1e8,
     .doc = "Output weight on the heading error, per stage."},
    {.path = "mpc.r.surge",
     .symbol = "R",
     .unit = "1/(1e5 N)^2",
     .unset = Unset::kMessageAbsent,
     // Per the square of the vessel's own bound, so that the increments cost
     // the same share of the objective on any vessel.
     .derive =
         [](const v1::ControllerConfig& c) {
           const double s = kPaperSurgeBound / SurgeBound(c);
           return kInputWeightAtPaperShip * (s * s);
         },
     .rule = "0.001 x (2e5 N / max |surge bound|)^2",
     .min_open = true,
     // The default x [1e-11, 1e11], as the weight's share scales (at the
     // paper's ship (1e-14, 1e8]: the upper end of the former default 0.1's
     // range, so that configurations and snapshots valid before stay valid).
     .default_factor = 1e11,
     .doc = "Input weight on the surge-force increments, per stage (eq. 18)."},
    {.path = "mpc.r.yaw",
     .symbol = "R",
     .unit = "1/(1e5 N m)^2",
     .unset = Unset::kMessageAbsent,
     .derive =
         [](const v1::ControllerConfig& c) {
           const double s = kPaperYawBound / YawBound(c);
           return kInputWeightAtPaperShip * (s * s);
         },
     .rule = "0.001 x (3e5 N m / max |yaw bound|)^2",
     .min_open = true,
     // The default x [1e-11, 1e11], as the weight's share scales (at the
     // paper's ship (1e-14, 1e8]: the upper end of the former default 0.1's
     // range, so that configurations and snapshots valid before stay valid).
     .default_factor = 1e11,
     .doc = "Input weight on the yaw-moment increments, per stage."},
    {.path = "mpc.terminal_weight",
     .default_value = 1,
     .max = 1e6,
     .doc = "Multiplier on Q at the last stage (1: no terminal weight)."},
    {.path = "mpc.reference_gain",
     .symbol = "K'",
     .max = 1,
     .max_open = true,
     .doc = "Reference shaping of the paper's section 3.5 (0: off)."},
    {.path = "mpc.rate_max.surge_n",
     .unit = "N",
     .unset = Unset::kNever,
     .doc = "Rate bound |du| per step on the surge force (0: none)."},
    {.path = "mpc.rate_max.yaw_nm",
     .unit = "N m",
     .unset = Unset::kNever,
     .doc = "Rate bound |du| per step on the yaw moment (0: none)."},
    {.path = "mpc.linearization",
     .default_value = v1::LINEARIZATION_MODE_LTV,
     .doc = "LTV: successive linearisation along the previous solution's prediction; PAPER: "
            "the paper's frozen model, eq. 7-8; PAPER_JACOBIAN: the paper's frozen structure "
            "with A_bar from the full model's Jacobian at x_k (affine term kept)."},
    {.path = "mpc.solver",
     .default_value = v1::SOLVER_KIND_QP,
     .doc = "QP: exact dense dual active-set QP; GA: genetic algorithm (the paper's section "
            "3.5)."},
    {.path = "mpc.drift_angle_reference",
     .unset = Unset::kAbsent,
     .derive =
         [](const v1::ControllerConfig& c) {
           return c.mpc().linearization() == v1::LINEARIZATION_MODE_LTV ? 1.0 : 0.0;
         },
     .rule = "true in LTV mode, false in the PAPER modes",
     .doc = "The heading term weighs the course over ground (heading + the drift angle the "
            "hull slides at + a current's crab angle, linearised along the plan) against the "
            "path tangent, instead of the heading; LTV mode only."},
    {.path = "mpc.course_fade_speed_mps",
     .unit = "m/s",
     // A speed of the hull's own scale, its Froude speed: the square root of
     // its size, the radius of gyration sqrt(m33 / m11) (a geometrically
     // similar hull at its similar speed fades alike). Exactly 0.6 at the
     // paper's ship. Not the top speed from the bounds: a low-speed model
     // (the supply vessel's, 13 m/s at full thrust) would fade too late.
     .derive =
         [](const v1::ControllerConfig& c) {
           const double size_ratio =
               (c.ship().m33_kgm2() / c.ship().m11_kg()) / (kPaperM33 / kPaperM11);
           return control::kDefaultCourseFadeSpeedMps * std::sqrt(std::sqrt(size_ratio));
         },
     .rule = "0.6 x sqrt(sqrt(ship.m33_kgm2 / ship.m11_kg) / 23.0 m), 23.0 m = sqrt(636e5 / "
             "120e3)",
     .min_open = true,
     .default_factor = 1e6,
     .doc = "With mpc.drift_angle_reference: the speed over ground from which the course is "
            "weighed in full; below it the heading term fades to the heading (all heading "
            "below a third of it)."},
    {.path = "mpc.qp.max_iterations",
     .derive =
         [](const v1::ControllerConfig& c) {
           // The cap for the largest problem of this size: 2 Nc inputs, and
           // 2 Nc rate rows (an update may switch rate bounds on).
           const int nv = 2 * static_cast<int>(c.mpc().control_horizon());
           return double(control::QpIterationCap(nv, nv));
         },
     .rule = "max(200, 16 x mpc.control_horizon)",
     .min = 1,
     .max = 100000,
     .doc = "Cap on the QP's working-set changes per solve; the default suffices for a cold "
            "solve of any problem of that size."},
    {.path = "mpc.ga.population",
     .default_value = 60,
     .min = 4,
     .max = 10000,
     .doc = "GA population."},
    {.path = "mpc.ga.generations",
     .default_value = 60,
     .min = 1,
     .max = 100000,
     .doc = "GA generations; a step's GA also stops early at the step's compute budget."},
    {.path = "mpc.ga.seed",
     .default_value = 1,
     .doc = "GA random seed: a run to completion is reproducible from it."},
    // Observers and estimator.
    {.path = "observer",
     .default_value = v1::OBSERVER_KIND_DIRECT,
     .doc = "State observer: DIRECT (filtered differentiator, eq. 9-10) or EKF (extended "
            "Kalman filter with disturbance states)."},
    {.path = "direct_observer.filter_time_constant_s",
     .symbol = "T",
     .unit = "s",
     .doc = "Filter of the direct observer's differentiator (0: a plain backward difference; "
            "its lag is what the estimator must undo, and noisy poses call for the EKF)."},
    // Before the sigmas: whether they were given decides the mode.
    {.path = "ekf.measurement_noise",
     .derive =
         [](const v1::ControllerConfig& c) {
           return static_cast<double>(c.ekf().position_sigma_m() != 0 ||
                                              c.ekf().heading_sigma_deg() != 0
                                          ? v1::MEASUREMENT_NOISE_MODE_FIXED
                                          : v1::MEASUREMENT_NOISE_MODE_ADAPTIVE);
         },
     .rule = "MEASUREMENT_NOISE_MODE_FIXED when ekf.position_sigma_m or ekf.heading_sigma_deg is "
             "given, otherwise MEASUREMENT_NOISE_MODE_ADAPTIVE",
     .doc = "How the EKF knows its measurement noise: ADAPTIVE estimates it online from the "
            "innovations (per channel, within [1 mm, ekf.max_position_sigma_m] and [0.01 deg, "
            "ekf.max_heading_sigma_deg], starting from the two sigmas), FIXED takes the sigmas "
            "as given."},
    EkfSigma("ekf.position_sigma_m", "m", 1.0,
             "Position measurement noise, per axis (ADAPTIVE: the estimate's starting value)."),
    EkfSigma("ekf.heading_sigma_deg", "deg", 0.5,
             "Heading measurement noise (ADAPTIVE: the estimate's starting value)."),
    {.path = "ekf.noise_time_constant_s",
     .unit = "s",
     .default_value = 15,
     .max = 3600,
     .min_open = true,
     .range_with_ekf_only = true,
     .doc = "ADAPTIVE: forgetting time of the measurement-noise estimate (an exponentially "
            "weighted average of the innovations)."},
    {.path = "ekf.max_position_sigma_m",
     .unit = "m",
     .derive =
         [](const v1::ControllerConfig& c) {
           return std::sqrt(c.ship().m33_kgm2() / c.ship().m11_kg());
         },
     .rule = "sqrt(ship.m33_kgm2 / ship.m11_kg) (the radius of gyration; 23 m at the paper's ship)",
     .min = 0.01,
     .max = 1e4,
     .range_with_ekf_only = true,
     .doc = "ADAPTIVE: ceiling of the estimated position noise (a fix scattered over the "
            "vessel's own size is no position)."},
    {.path = "ekf.max_heading_sigma_deg",
     .unit = "deg",
     .default_value = 10,
     .min = 0.1,
     .max = 180,
     .range_with_ekf_only = true,
     .doc = "ADAPTIVE: ceiling of the estimated heading noise."},
    // The process and initial noises are sized by the vessel: its peak
    // accelerations (bound / mass), steady speeds (bound / damping), bounds,
    // and per sqrt(s) by its damping time constants (m / d).
    EkfSigma(
        "ekf.velocity_process_sigma", "m/s per sqrt(s)",
        [](const v1::ControllerConfig& c) {
          return Scaled(0.01, SurgeBound(c) / c.ship().m11_kg(), kPaperSurgeBound / kPaperM11) *
                 RootTime(c.ship().m11_kg(), c.ship().d11_kgps(), kPaperM11, kPaperD11);
        },
        "0.01 x (max |surge bound| / ship.m11_kg) / (2e5 N / 120e3 kg) x sqrt((ship.m11_kg / "
        "ship.d11_kgps) / (120e3 / 215e2 s))",
        "Process noise on u and v (model mismatch in the kinetics)."),
    EkfSigma(
        "ekf.yaw_rate_process_sigma", "rad/s per sqrt(s)",
        [](const v1::ControllerConfig& c) {
          return Scaled(0.001, YawBound(c) / c.ship().m33_kgm2(), kPaperYawBound / kPaperM33) *
                 RootTime(c.ship().m33_kgm2(), c.ship().d33_kgm2ps(), kPaperM33, kPaperD33);
        },
        "0.001 x (max |yaw bound| / ship.m33_kgm2) / (3e5 N m / 636e5 kg m^2) x "
        "sqrt((ship.m33_kgm2 / ship.d33_kgm2ps) / (636e5 / 802e4 s))",
        "Process noise on r."),
    EkfSigma(
        "ekf.disturbance_process_sigma", "N m per sqrt(s)",
        [](const v1::ControllerConfig& c) {
          return Scaled(2000, YawBound(c), kPaperYawBound) /
                 RootTime(c.ship().m33_kgm2(), c.ship().d33_kgm2ps(), kPaperM33, kPaperD33);
        },
        "2000 x (max |yaw bound| / 3e5 N m) / sqrt((ship.m33_kgm2 / ship.d33_kgm2ps) / (636e5 / "
        "802e4 s))",
        "Random walk of the yaw-moment disturbance d_r."),
    EkfSigma("ekf.current_process_sigma", "m/s per sqrt(s)", 0.003,
             "Random walk of each ocean-current component."),
    {.path = "ekf.estimate_current",
     .unset = Unset::kAbsent,
     .default_value = 1,
     .doc = "Whether the filter estimates an earth-fixed ocean current."},
    EkfSigma(
        "ekf.surge_disturbance_process_sigma", "N per sqrt(s)",
        [](const v1::ControllerConfig& c) {
          return Scaled(1500, SurgeBound(c), kPaperSurgeBound) /
                 RootTime(c.ship().m11_kg(), c.ship().d11_kgps(), kPaperM11, kPaperD11);
        },
        "1500 x (max |surge bound| / 2e5 N) / sqrt((ship.m11_kg / ship.d11_kgps) / (120e3 / "
        "215e2 s))",
        "Random walk of the surge-force disturbance d_u."),
    EkfSigma(
        "ekf.initial_velocity_sigma_mps", "m/s",
        [](const v1::ControllerConfig& c) {
          return Scaled(2.0, SurgeBound(c) / c.ship().d11_kgps(), kPaperSurgeBound / kPaperD11);
        },
        "2 x (max |surge bound| / ship.d11_kgps) / (2e5 N / 215e2 kg/s)",
        "Initial uncertainty of u and v after a reset."),
    EkfSigma(
        "ekf.initial_yaw_rate_sigma_radps", "rad/s",
        [](const v1::ControllerConfig& c) {
          return Scaled(0.02, YawBound(c) / c.ship().d33_kgm2ps(), kPaperYawBound / kPaperD33);
        },
        "0.02 x (max |yaw bound| / ship.d33_kgm2ps) / (3e5 N m / 802e4 kg m^2/s)",
        "Initial uncertainty of r after a reset."),
    EkfSigma(
        "ekf.initial_disturbance_sigma", "N, N m",
        [](const v1::ControllerConfig& c) {
          return Scaled(3e4, std::max(SurgeBound(c), YawBound(c)), kPaperYawBound);
        },
        "3e4 x max(max |surge bound|, max |yaw bound|) / 3e5",
        "Initial uncertainty of d_u and d_r after a reset."),
    {.path = "ekf.initial_current_sigma_mps",
     .unit = "m/s",
     .unset = Unset::kAbsent,
     .default_value = 0.2,
     .max = 0.2 * kMaxEkfSigmaFactor,
     .range_with_ekf_only = true,
     .doc = "Initial uncertainty of each current component after a reset (explicitly 0: the "
            "current starts known to be zero)."},
    {.path = "estimator.lowpass_time_constant_s",
     .unit = "s",
     .doc = "First-order low-pass on the uncertainty estimate of eq. 15 (0: none)."},
    {.path = "estimator.slope_time_constant_s",
     .unit = "s",
     // A time of the hull's own scale, its yaw time constant (a
     // Froude-similar hull at its similar sample time smooths alike);
     // exactly 2 s at the paper's ship.
     .derive =
         [](const v1::ControllerConfig& c) {
           return Scaled(2.0, c.ship().m33_kgm2() / c.ship().d33_kgm2ps(), kPaperM33 / kPaperD33);
         },
     .rule = "2 x (ship.m33_kgm2 / ship.d33_kgm2ps) / (636e5 / 802e4 s)",
     .min_open = true,
     .default_factor = 1e6,
     .doc = "With estimator.delay_compensated: smoothing time of the estimate's slope, which "
            "extrapolates it over the observer's lag."},
    {.path = "estimator.compensate",
     .unset = Unset::kAbsent,
     .default_value = 1,
     .doc = "Subtract d_hat from the MPC output before applying it (step 7)."},
    {.path = "estimator.delay_compensated",
     .unset = Unset::kAbsent,
     .derive =
         [](const v1::ControllerConfig& c) {
           return c.mpc().linearization() == v1::LINEARIZATION_MODE_LTV ? 1.0 : 0.0;
         },
     .rule = "true in LTV mode, false in the PAPER modes",
     .doc = "With the direct observer: form eq. 15's residual at the times the observer's "
            "lagged velocity refers to (control/delay_compensated_estimator.h)."},
    // LOS + PID.
    {.path = "los_pid.lookahead_m",
     .unit = "m",
     .default_value = 40,
     .min_open = true,
     .doc = "LOS lookahead distance."},
    {.path = "los_pid.heading_kp",
     .unit = "N m / rad",
     .default_value = 4e6,
     .doc = "Heading loop proportional gain."},
    {.path = "los_pid.heading_ki",
     .unit = "N m / (rad s)",
     .default_value = 8e4,
     .doc = "Heading loop integral gain."},
    {.path = "los_pid.heading_kd",
     .unit = "N m s / rad",
     .default_value = 2e7,
     .doc = "Heading loop derivative gain."},
    {.path = "los_pid.surge_kp",
     .unit = "N / (m/s)",
     .default_value = 2e5,
     .doc = "Surge-speed loop proportional gain."},
    {.path = "los_pid.surge_ki",
     .unit = "N / m",
     .default_value = 2e4,
     .doc = "Surge-speed loop integral gain."},
    {.path = "los_pid.along_track_gain",
     .unit = "(m/s) / m",
     .default_value = 0.2,
     .doc = "Along-track speed correction."},
    {.path = "los_pid.max_speed_correction_mps",
     .unit = "m/s",
     .unset = Unset::kAbsent,
     .default_value = 1.0,
     .doc = "Saturation of the along-track speed correction (explicitly 0: none)."},
    {.path = "los_pid.feedforward_lead_s",
     .unit = "s",
     .unset = Unset::kAbsent,
     .default_value = 3.0,
     .doc = "How far ahead the feed-forward reads the reference (explicitly 0: no lead)."},
    {.path = "los_pid.cross_track_integral_gain",
     .symbol = "sigma",
     .doc = "Integral LOS gain (0: the classic LOS)."},
    {.path = "los_pid.compensate_current",
     .unset = Unset::kAbsent,
     .default_value = 1,
     .doc = "With an observer that estimates the current (EKF): crab into it and correct the "
            "water speed for it."},
    // Pose gate (control/pose_gate.h); the envelope's defaults scale with the vessel.
    {.path = "pose_gate.position_gate_m",
     .unit = "m",
     .derive =
         [](const v1::ControllerConfig& c) {
           return Ekf(c) ? std::max(kDefaultPositionGateM, 4.0 * c.ekf().position_sigma_m())
                         : kDefaultPositionGateM;
         },
     .rule = "4; with the EKF max(4, 4 x ekf.position_sigma_m)",
     .min_open = true,
     .doc = "Innovation radius after an accepted fix."},
    {.path = "pose_gate.position_gate_growth_mps",
     .unit = "m/s",
     .default_value = 1,
     .doc = "Growth of the position gate per second since the last accepted fix."},
    {.path = "pose_gate.heading_gate_deg",
     .unit = "deg",
     .derive =
         [](const v1::ControllerConfig& c) {
           return Ekf(c) ? std::min(180.0, std::max(kDefaultHeadingGateDeg,
                                                    4.0 * c.ekf().heading_sigma_deg()))
                         : kDefaultHeadingGateDeg;
         },
     .rule = "30; with the EKF min(180, max(30, 4 x ekf.heading_sigma_deg))",
     .max = 180,
     .min_open = true,
     .doc = "Heading innovation bound after an accepted fix."},
    {.path = "pose_gate.heading_gate_growth_degps",
     .unit = "deg/s",
     .default_value = 10,
     .doc = "Growth of the heading gate per second since the last accepted fix."},
    {.path = "pose_gate.reinitialize_after_s",
     .unit = "s",
     .default_value = 5,
     .min_open = true,
     .doc = "Time without an accepted fix after which two agreeing fixes re-initialise the "
            "estimates."},
    {.path = "pose_gate.max_speed_mps",
     .unit = "m/s",
     .derive =
         [](const v1::ControllerConfig& c) {
           return 2.0 * MaxAbs(c.bounds().min(), c.bounds().max(), true) / c.ship().d11_kgps() +
                  5.0;
         },
     .rule = "2 x max |surge bound| / ship.d11_kgps + 5",
     .min_open = true,
     .doc = "Plausible speed over ground of the estimate (2 x the steady speed at full surge "
            "force, + 5 m/s)."},
    {.path = "pose_gate.max_yaw_rate_radps",
     .unit = "rad/s",
     .derive =
         [](const v1::ControllerConfig& c) {
           return 2.0 * MaxAbs(c.bounds().min(), c.bounds().max(), false) / c.ship().d33_kgm2ps() +
                  0.5;
         },
     .rule = "2 x max |yaw bound| / ship.d33_kgm2ps + 0.5",
     .min_open = true,
     .doc = "Plausible yaw rate of the estimate (2 x the steady yaw rate at full moment, "
            "+ 0.5 rad/s)."},
};

// The message holding the leaf of `path` and the leaf's field. Absent
// messages on the way are read as their defaults (const) or created.
const Message& ConstParent(const Message& root, absl::string_view path,
                           const FieldDescriptor** leaf) {
  const Message* m = &root;
  std::vector<absl::string_view> parts = absl::StrSplit(path, '.');
  for (size_t i = 0; i + 1 < parts.size(); ++i) {
    const FieldDescriptor* f = m->GetDescriptor()->FindFieldByName(std::string(parts[i]));
    m = &m->GetReflection()->GetMessage(*m, f);
  }
  *leaf = m->GetDescriptor()->FindFieldByName(std::string(parts.back()));
  return *m;
}

Message* MutableParent(Message* root, absl::string_view path, const FieldDescriptor** leaf) {
  Message* m = root;
  std::vector<absl::string_view> parts = absl::StrSplit(path, '.');
  for (size_t i = 0; i + 1 < parts.size(); ++i) {
    const FieldDescriptor* f = m->GetDescriptor()->FindFieldByName(std::string(parts[i]));
    m = m->GetReflection()->MutableMessage(m, f);
  }
  *leaf = m->GetDescriptor()->FindFieldByName(std::string(parts.back()));
  return m;
}

// Whether the message that holds the leaf of `path` is present.
bool ParentPresent(const Message& root, absl::string_view path) {
  const Message* m = &root;
  std::vector<absl::string_view> parts = absl::StrSplit(path, '.');
  for (size_t i = 0; i + 1 < parts.size(); ++i) {
    const FieldDescriptor* f = m->GetDescriptor()->FindFieldByName(std::string(parts[i]));
    if (!m->GetReflection()->HasField(*m, f)) return false;
    m = &m->GetReflection()->GetMessage(*m, f);
  }
  return true;
}

double Get(const Message& m, const FieldDescriptor* f) {
  const Reflection* r = m.GetReflection();
  switch (f->cpp_type()) {
    case FieldDescriptor::CPPTYPE_DOUBLE:
      return r->GetDouble(m, f);
    case FieldDescriptor::CPPTYPE_UINT32:
      return r->GetUInt32(m, f);
    case FieldDescriptor::CPPTYPE_UINT64:
      return static_cast<double>(r->GetUInt64(m, f));
    case FieldDescriptor::CPPTYPE_BOOL:
      return r->GetBool(m, f) ? 1 : 0;
    case FieldDescriptor::CPPTYPE_ENUM:
      return r->GetEnumValue(m, f);
    default:  // no such leaves in ControllerConfig (parameters_test)
      return std::nan("");
  }
}

void Set(Message* m, const FieldDescriptor* f, double v) {
  const Reflection* r = m->GetReflection();
  switch (f->cpp_type()) {
    case FieldDescriptor::CPPTYPE_DOUBLE:
      return r->SetDouble(m, f, v);
    case FieldDescriptor::CPPTYPE_UINT32:
      return r->SetUInt32(m, f, static_cast<uint32_t>(v));
    case FieldDescriptor::CPPTYPE_UINT64:
      return r->SetUInt64(m, f, static_cast<uint64_t>(v));
    case FieldDescriptor::CPPTYPE_BOOL:
      return r->SetBool(m, f, v != 0);
    case FieldDescriptor::CPPTYPE_ENUM:
      return r->SetEnumValue(m, f, static_cast<int>(v));
    default:
      return;
  }
}

bool IsNumber(const FieldDescriptor* f) {
  return f->cpp_type() != FieldDescriptor::CPPTYPE_BOOL &&
         f->cpp_type() != FieldDescriptor::CPPTYPE_ENUM;
}
bool IsDouble(const FieldDescriptor* f) { return f->cpp_type() == FieldDescriptor::CPPTYPE_DOUBLE; }

const FieldDescriptor* Leaf(absl::string_view path) {
  const FieldDescriptor* f;
  ConstParent(v1::ControllerConfig::default_instance(), path, &f);
  return f;
}

std::string Number(double v) { return absl::StrCat(v); }

std::string DefaultText(const Parameter& p) {
  if (p.derive != nullptr) return std::string(p.rule);
  const FieldDescriptor* f = Leaf(p.path);
  if (f->cpp_type() == FieldDescriptor::CPPTYPE_BOOL)
    return p.default_value != 0 ? "true" : "false";
  if (f->cpp_type() == FieldDescriptor::CPPTYPE_ENUM) {
    return f->enum_type()->FindValueByNumber(static_cast<int>(p.default_value))->name();
  }
  return Number(p.default_value);
}

std::string UnsetText(const Parameter& p) {
  switch (p.unset) {
    case Unset::kZero:
      return Leaf(p.path)->cpp_type() == FieldDescriptor::CPPTYPE_ENUM ? "UNSPECIFIED" : "0";
    case Unset::kAbsent:
      return "absent";
    case Unset::kMessageAbsent:
      return absl::StrCat(p.path.substr(0, p.path.rfind('.')), " absent");
    case Unset::kAllZero:
      return absl::StrCat("all of ", p.path.substr(0, p.path.find('.')), " 0");
    case Unset::kAllOrNone:
      return absl::StrCat("all of ", p.path.substr(0, p.path.find('.')), " 0 (some 0: refused)");
    case Unset::kNever:
      return "-";
  }
  return "";
}

std::string AcceptedText(const Parameter& p) {
  const FieldDescriptor* f = Leaf(p.path);
  if (f->cpp_type() == FieldDescriptor::CPPTYPE_BOOL) return "true, false";
  if (f->cpp_type() == FieldDescriptor::CPPTYPE_ENUM) {
    std::string s;
    for (int i = 1; i < f->enum_type()->value_count(); ++i) {
      absl::StrAppend(&s, i > 1 ? ", " : "", f->enum_type()->value(i)->name());
    }
    return s;
  }
  if (f->cpp_type() == FieldDescriptor::CPPTYPE_UINT64 && p.max == kUnbounded) return "any";
  std::string s = RangeText(p);
  if (p.range_with_ekf_only) absl::StrAppend(&s, " with the EKF (otherwise >= 0)");
  return s;
}

}  // namespace

absl::Span<const Parameter> ControllerParameters() { return kParameters; }

const Parameter* FindParameter(absl::string_view path) {
  for (const Parameter& p : kParameters) {
    if (p.path == path) return &p;
  }
  return nullptr;
}

double ParameterValue(const v1::ControllerConfig& c, absl::string_view path) {
  const FieldDescriptor* f;
  const Message& m = ConstParent(c, path, &f);
  return Get(m, f);
}

absl::Status FillDefault(const Parameter& p, const v1::ControllerConfig& input,
                         v1::ControllerConfig* c) {
  const FieldDescriptor* f;
  const Message& now = ConstParent(*c, p.path, &f);
  const double v = Get(now, f);
  if (IsDouble(f) && !std::isfinite(v)) {
    return absl::InvalidArgumentError(absl::StrCat(p.path, " is not finite"));
  }
  bool unset = false;
  switch (p.unset) {
    case Unset::kZero:
      if (IsDouble(f) && v < 0) {
        return absl::InvalidArgumentError(absl::StrCat(p.path, " must be >= 0, got ", v));
      }
      if (f->cpp_type() == FieldDescriptor::CPPTYPE_ENUM &&
          f->enum_type()->FindValueByNumber(static_cast<int>(v)) == nullptr) {
        return absl::InvalidArgumentError(
            absl::StrCat("unknown ", p.path, " ", v, " (not a ", f->enum_type()->full_name(), ")"));
      }
      unset = v == 0;
      break;
    case Unset::kAbsent:
      unset = !now.GetReflection()->HasField(now, f);
      if (!unset && IsDouble(f) && !(v >= 0)) {
        return absl::InvalidArgumentError(
            absl::StrCat(p.path, " must be finite and >= 0, got ", v));
      }
      break;
    case Unset::kMessageAbsent:
      unset = !ParentPresent(input, p.path);
      break;
    case Unset::kAllZero:
    case Unset::kAllOrNone: {
      const absl::string_view group = p.path.substr(0, p.path.find('.') + 1);
      std::vector<absl::string_view> zero;
      int members = 0;
      for (const Parameter& q : kParameters) {
        if (q.unset == p.unset && absl::StartsWith(q.path, group)) {
          ++members;
          const double w = ParameterValue(input, q.path);
          // A bad figure is its own error, before the group's.
          if (p.unset == Unset::kAllOrNone && !std::isfinite(w)) {
            return absl::InvalidArgumentError(absl::StrCat(q.path, " is not finite"));
          }
          if (p.unset == Unset::kAllOrNone && w < 0) {
            return absl::InvalidArgumentError(absl::StrCat(q.path, " must be >= 0, got ", w));
          }
          if (w == 0) zero.push_back(q.path);
        }
      }
      unset = static_cast<int>(zero.size()) == members;
      if (p.unset == Unset::kAllOrNone && !unset && !zero.empty()) {
        return absl::InvalidArgumentError(absl::StrCat(
            group.substr(0, group.size() - 1), ": give all of its fields or none; ",
            absl::StrJoin(zero, ", "), zero.size() == 1 ? " is" : " are",
            " 0 (unset) while others are set (the defaults are the paper's ship, whose "
            "figures do not mix with another vessel's)"));
      }
      break;
    }
    case Unset::kNever:
      return absl::OkStatus();
  }
  // Zero-defaulted fields (and bounds) are always written, so that the
  // effective configuration holds every message they live in.
  if (unset || p.unset == Unset::kZero || p.unset == Unset::kAllZero ||
      p.unset == Unset::kAllOrNone) {
    Message* m = MutableParent(c, p.path, &f);
    if (unset) Set(m, f, p.derive != nullptr ? p.derive(*c) : p.default_value);
  }
  return absl::OkStatus();
}

ParameterRange RangeOf(const Parameter& p, const v1::ControllerConfig& c) {
  if (p.default_factor > 0) {
    const double def = p.derive != nullptr ? p.derive(c) : p.default_value;
    return {def / p.default_factor, def * p.default_factor};
  }
  return {p.min_field.empty() ? p.min : ParameterValue(c, p.min_field), p.max};
}

std::string RangeText(const Parameter& p) {
  if (p.default_factor > 0) {
    return absl::StrCat("in ", p.min_open ? "(" : "[", "default / ", Number(p.default_factor),
                        ", default x ", Number(p.default_factor), p.max_open ? ")" : "]");
  }
  const std::string lo = p.min_field.empty() ? Number(p.min) : std::string(p.min_field);
  if (p.min == -kUnbounded && p.max == kUnbounded) return "finite";
  if (p.max == kUnbounded) return absl::StrCat(p.min_open ? "> " : ">= ", lo);
  return absl::StrCat("in ", p.min_open ? "(" : "[", lo, ", ", Number(p.max),
                      p.max_open ? ")" : "]");
}

absl::Status CheckRange(const Parameter& p, const v1::ControllerConfig& c) {
  const FieldDescriptor* f;
  const Message& m = ConstParent(c, p.path, &f);
  if (!IsNumber(f)) return absl::OkStatus();
  if (p.range_with_ekf_only && !Ekf(c)) return absl::OkStatus();
  const double v = Get(m, f);
  const ParameterRange range = RangeOf(p, c);
  const bool above = p.min_open ? v > range.lo : v >= range.lo;
  const bool below = p.max_open ? v < range.hi : v <= range.hi;
  if (above && below && std::isfinite(v)) return absl::OkStatus();
  // A range relative to the default also says its numbers for this vessel.
  const std::string numbers =
      p.default_factor > 0 ? absl::StrCat(" (here ", p.min_open ? "(" : "[", Number(range.lo), ", ",
                                          Number(range.hi), p.max_open ? ")" : "]", ")")
                           : "";
  return absl::InvalidArgumentError(absl::StrCat(
      p.path, p.symbol.empty() ? "" : absl::StrCat(" (", p.symbol, ")"), " must be ", RangeText(p),
      numbers, p.unit.empty() ? "" : absl::StrCat(" ", p.unit), ", got ", v));
}

std::string ConfigurationReferenceMarkdown() {
  std::string s =
      "<!-- Generated from config/parameters.cc by shipctl_config_reference; do not edit. "
      "Regenerate: cmake --build build --target update_configuration_doc -->\n"
      "# Controller configuration reference\n\n"
      "Every scalar field of `shipctl.v1.ControllerConfig` (proto/shipctl/v1/controller.proto): "
      "what it takes when unset, the values accepted, its unit and meaning. CreateSession and "
      "UpdateSession (and the simulator's scenario files) fill the defaults and return the "
      "*effective* configuration; a value outside its range is refused with INVALID_ARGUMENT "
      "naming the field. Doubles must be finite everywhere.\n\n"
      "| Field | Symbol | Unit | Default | Taken when | Accepted | Meaning |\n"
      "|---|---|---|---|---|---|---|\n";
  // A '|' inside a cell would end it.
  const auto cell = [](absl::string_view text) {
    return absl::StrReplaceAll(text, {{"|", "\\|"}});
  };
  for (const Parameter& p : kParameters) {
    absl::StrAppend(&s, "| `", p.path, "` | ", p.symbol, " | ", p.unit, " | ", cell(DefaultText(p)),
                    " | ", UnsetText(p), " | ", cell(AcceptedText(p)), " | ", cell(p.doc), " |\n");
  }
  absl::StrAppend(
      &s,
      "\n## Rules across fields\n\n"
      "Checked after the defaults are filled; they keep an accepted configuration steppable "
      "(the model's fixed-substep integrations and the EKF's covariances stay finite) and its "
      "work per step bounded.\n\n",
      "- `ship.m22_kg / ship.m11_kg` in [", 1 / kMaxMassRatio, ", ", kMaxMassRatio, "].\n",
      "- `ship.m33_kgm2 / ship.m11_kg` (radius of gyration squared) in [", kMinGyrationSquaredM2,
      ", ", kMaxGyrationSquaredM2, "] m^2.\n",
      "- Damping time constants `m11/d11`, `m22/d22`, `m33/d33` >= ", kMinDampingTimeConstantS,
      " s.\n", "- `ship.m23_kgm`^2 < `ship.m22_kg` x `ship.m33_kgm2` (M positive definite).\n",
      "- Quadratic damping: `m11 / (2 du_quad U)`, `m22 / (2 dv_quad U)`, `m33 / (2 dr_quad R)` "
      ">= ",
      kMinDampingTimeConstantS,
      " s, with U, R the linear model's steady speed and yaw "
      "rate at full input.\n",
      "- `bounds`: min < max in each channel; max |surge bound| / `ship.m11_kg` <= ",
      kMaxSurgeAccelerationMps2,
      " m/s^2; max |yaw bound| / `ship.m33_kgm2` <= ", kMaxYawAccelerationRadps2, " rad/s^2.\n",
      "- `mpc.control_horizon` <= `mpc.horizon`.\n", "- `mpc.q`: not all zero.\n",
      "- `mpc.drift_angle_reference` only with `mpc.linearization` LTV.\n",
      "- `mpc.ga.population` x `mpc.ga.generations` <= ", kMaxGaEvaluations,
      "; the session also bounds population x (generations + 1) x control_horizon^2 "
      "(session/session.h, kMaxGaWork).\n");
  return s;
}

}  // namespace shipctl
