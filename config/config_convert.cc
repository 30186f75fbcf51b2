#include "config/config_convert.h"

#include <algorithm>
#include <cmath>
#include <cstdint>

#include "absl/strings/match.h"
#include "absl/strings/str_cat.h"
#include "config/parameters.h"
#include "control/direct_observer.h"
#include "control/discretization.h"
#include "control/disturbance_estimator.h"
#include "control/ekf_observer.h"
#include "control/los_pid_controller.h"
#include "control/path.h"
#include "control/qp_solver.h"

namespace shipctl {
namespace {

using control::Vector2d;
using control::Vector3d;

#define SHIPCTL_RETURN_IF_ERROR(expr)         \
  do {                                        \
    if (absl::Status _s = (expr); !_s.ok()) { \
      return _s;                              \
    }                                         \
  } while (0)

// The table's defaults of the fields under `prefix` ("ship.").
absl::Status FillDefaults(absl::string_view prefix, v1::ControllerConfig* c) {
  const v1::ControllerConfig input = *c;
  for (const Parameter& p : ControllerParameters()) {
    if (absl::StartsWith(p.path, prefix)) SHIPCTL_RETURN_IF_ERROR(FillDefault(p, input, c));
  }
  return absl::OkStatus();
}

// The ranges of config_convert.h that keep the model's integrations finite
// (a session that passes them can step; outside them it refuses every step
// after its first). The messages name the field and the range.
absl::Status CheckSteppableShip(const control::ShipParams& p) {
  const auto range = [](double v, double lo, double hi, absl::string_view what) {
    if (v >= lo && v <= hi) return absl::OkStatus();
    return absl::InvalidArgumentError(
        absl::StrCat(what, " must be in [", lo, ", ", hi, "], got ", v));
  };
  SHIPCTL_RETURN_IF_ERROR(range(p.m11, kMinMassKg, kMaxMassKg, "ship.m11_kg"));
  SHIPCTL_RETURN_IF_ERROR(range(p.m22, kMinMassKg, kMaxMassKg, "ship.m22_kg"));
  SHIPCTL_RETURN_IF_ERROR(
      range(p.m22 / p.m11, 1 / kMaxMassRatio, kMaxMassRatio, "ship.m22_kg / ship.m11_kg"));
  SHIPCTL_RETURN_IF_ERROR(range(p.m33 / p.m11, kMinGyrationSquaredM2, kMaxGyrationSquaredM2,
                                "ship.m33_kgm2 / ship.m11_kg (radius of gyration squared, m^2)"));
  const struct {
    double m, d;
    const char* name;
  } axes[] = {{p.m11, p.d11, "ship.m11_kg / ship.d11_kgps"},
              {p.m22, p.d22, "ship.m22_kg / ship.d22_kgps"},
              {p.m33, p.d33, "ship.m33_kgm2 / ship.d33_kgm2ps"}};
  for (const auto& a : axes) {
    if (!(a.m / a.d >= kMinDampingTimeConstantS)) {
      return absl::InvalidArgumentError(
          absl::StrCat(a.name, " (damping time constant) must be >= ", kMinDampingTimeConstantS,
                       " s, got ", a.m / a.d, " s"));
    }
  }
  return absl::OkStatus();
}

absl::Status CheckSteppableBounds(const control::InputBounds& b, const control::ShipParams& p) {
  const double surge = std::max(std::abs(b.min[0]), std::abs(b.max[0])) / p.m11;
  const double yaw = std::max(std::abs(b.min[1]), std::abs(b.max[1])) / p.m33;
  if (!(surge <= kMaxSurgeAccelerationMps2)) {
    return absl::InvalidArgumentError(absl::StrCat(
        "bounds: the surge bound over ship.m11_kg must be <= ", kMaxSurgeAccelerationMps2,
        " m/s^2, got ", surge));
  }
  if (!(yaw <= kMaxYawAccelerationRadps2)) {
    return absl::InvalidArgumentError(absl::StrCat(
        "bounds: the yaw bound over ship.m33_kgm2 must be <= ", kMaxYawAccelerationRadps2,
        " rad/s^2, got ", yaw));
  }
  // Quadratic damping shortens the time constant with speed: at the linear
  // model's steady speeds at full input (more than the vessel reaches) it
  // must stay within the integrations' range too.
  const double speed = std::max(std::abs(b.min[0]), std::abs(b.max[0])) / p.d11;
  const double rate = std::max(std::abs(b.min[1]), std::abs(b.max[1])) / p.d33;
  const struct {
    double m, dq, speed;
    const char* name;
  } quads[] = {{p.m11, p.du_quad, speed, "ship.du_quad_kgpm"},
               {p.m22, p.dv_quad, speed, "ship.dv_quad_kgpm"},
               {p.m33, p.dr_quad, rate, "ship.dr_quad_kgm2"}};
  for (const auto& q : quads) {
    const double t = q.m / (2 * q.dq * q.speed);
    if (q.dq > 0 && !(t >= kMinDampingTimeConstantS)) {
      return absl::InvalidArgumentError(absl::StrCat(
          q.name, ": the damping time constant at the steady speed of full input must be >= ",
          kMinDampingTimeConstantS, " s, got ", t, " s"));
    }
  }
  return absl::OkStatus();
}

}  // namespace

control::Vector3d ToVector(const v1::Pose& p) { return {p.x_m(), p.y_m(), p.psi_rad()}; }
v1::Pose ToPose(const control::Vector3d& v) {
  v1::Pose p;
  p.set_x_m(v[0]);
  p.set_y_m(v[1]);
  p.set_psi_rad(v[2]);
  return p;
}
v1::Input ToInput(const control::Vector2d& v) {
  v1::Input in;
  in.set_surge_n(v[0]);
  in.set_yaw_nm(v[1]);
  return in;
}
control::Vector2d ToVector(const v1::Input& in) { return {in.surge_n(), in.yaw_nm()}; }

absl::StatusOr<control::ShipParams> ToShipParams(const v1::ShipParameters& in) {
  v1::ControllerConfig c;
  *c.mutable_ship() = in;
  SHIPCTL_RETURN_IF_ERROR(FillDefaults("ship.", &c));
  const v1::ShipParameters& p = c.ship();
  control::ShipParams out{p.m11_kg(),   p.m22_kg(),   p.m33_kgm2(),
                          p.d11_kgps(), p.d22_kgps(), p.d33_kgm2ps()};
  out.m23 = p.m23_kgm();
  out.d23 = p.d23_kgmps();
  out.d32 = p.d32_kgmps();
  out.du_quad = p.du_quad_kgpm();
  out.dv_quad = p.dv_quad_kgpm();
  out.dr_quad = p.dr_quad_kgm2();
  const struct {
    double v;
    const char* name;
  } terms[] = {{out.m23, "ship.m23_kgm"},          {out.d23, "ship.d23_kgmps"},
               {out.d32, "ship.d32_kgmps"},        {out.du_quad, "ship.du_quad_kgpm"},
               {out.dv_quad, "ship.dv_quad_kgpm"}, {out.dr_quad, "ship.dr_quad_kgm2"}};
  for (const auto& t : terms) {
    if (!std::isfinite(t.v))
      return absl::InvalidArgumentError(absl::StrCat(t.name, " is not finite"));
  }
  for (int i = 3; i < 6; ++i) {
    if (terms[i].v < 0) {
      return absl::InvalidArgumentError(
          absl::StrCat(terms[i].name, " must be >= 0, got ", terms[i].v));
    }
  }
  if (!(out.m23 * out.m23 < out.m22 * out.m33)) {
    return absl::InvalidArgumentError(
        absl::StrCat("ship.m23_kgm (m23) must have m23^2 < ship.m22_kg x ship.m33_kgm2 (M positive "
                     "definite), got ",
                     out.m23));
  }
  SHIPCTL_RETURN_IF_ERROR(out.Validate());
  return out;
}

v1::ShipParameters FromShipParams(const control::ShipParams& p) {
  v1::ShipParameters out;
  out.set_m11_kg(p.m11);
  out.set_m22_kg(p.m22);
  out.set_m33_kgm2(p.m33);
  out.set_d11_kgps(p.d11);
  out.set_d22_kgps(p.d22);
  out.set_d33_kgm2ps(p.d33);
  out.set_m23_kgm(p.m23);
  out.set_d23_kgmps(p.d23);
  out.set_d32_kgmps(p.d32);
  out.set_du_quad_kgpm(p.du_quad);
  out.set_dv_quad_kgpm(p.dv_quad);
  out.set_dr_quad_kgm2(p.dr_quad);
  return out;
}

absl::StatusOr<control::InputBounds> ToInputBounds(const v1::InputBounds& b) {
  v1::ControllerConfig c;
  *c.mutable_bounds() = b;
  SHIPCTL_RETURN_IF_ERROR(FillDefaults("bounds.", &c));
  control::InputBounds out;
  out.min = ToVector(c.bounds().min());
  out.max = ToVector(c.bounds().max());
  if (absl::Status s = out.Validate(); !s.ok()) {
    return absl::InvalidArgumentError(absl::StrCat("bounds: ", s.message()));
  }
  return out;
}

absl::StatusOr<std::shared_ptr<const control::Reference>> ToReference(const v1::PathSpec& path) {
  if (path.segments_size() > 0 && path.waypoints_size() > 0) {
    return absl::InvalidArgumentError("path: give segments or waypoints, not both");
  }
  if (path.segments_size() > 0) {
    std::vector<control::PathSegmentSpec> segs;
    for (const v1::PathSegment& s : path.segments()) {
      switch (s.kind_case()) {
        case v1::PathSegment::kLine:
          segs.push_back(control::LineSegmentSpec{s.line().length_m(), s.line().speed_mps()});
          break;
        case v1::PathSegment::kArc:
          segs.push_back(control::ArcSegmentSpec{s.arc().radius_m(), s.arc().turn_angle_rad(),
                                                 s.arc().speed_mps()});
          break;
        default:
          return absl::InvalidArgumentError("path: a segment is neither a line nor an arc");
      }
    }
    auto p =
        control::SegmentPath::Create(ToVector(path.start()), path.start_time_s(), std::move(segs));
    if (!p.ok()) return absl::InvalidArgumentError(absl::StrCat("path: ", p.status().message()));
    return std::shared_ptr<const control::Reference>(std::move(*p));
  }
  if (path.waypoints_size() > 0) {
    std::vector<control::WaypointSpec> wps;
    for (const v1::Waypoint& w : path.waypoints()) wps.push_back({w.t_s(), w.x_m(), w.y_m()});
    auto p = control::WaypointPath::Create(std::move(wps));
    if (!p.ok()) return absl::InvalidArgumentError(absl::StrCat("path: ", p.status().message()));
    return std::shared_ptr<const control::Reference>(std::move(*p));
  }
  return std::shared_ptr<const control::Reference>();
}

void FillPathElements(const control::Reference* reference, v1::PathSpec* path) {
  path->clear_segments();
  path->clear_waypoints();
  if (const auto* wp = dynamic_cast<const control::WaypointPath*>(reference)) {
    path->mutable_waypoints()->Reserve(wp->size());
    for (int i = 0; i < wp->size(); ++i) {
      const control::WaypointSpec w = wp->waypoint(i);
      v1::Waypoint* out = path->add_waypoints();
      out->set_t_s(w.t_s);
      out->set_x_m(w.x_m);
      out->set_y_m(w.y_m);
    }
  } else if (const auto* sp = dynamic_cast<const control::SegmentPath*>(reference)) {
    path->mutable_segments()->Reserve(static_cast<int>(sp->segments().size()));
    for (const control::PathSegmentSpec& spec : sp->segments()) {
      v1::PathSegment* out = path->add_segments();
      if (const auto* line = std::get_if<control::LineSegmentSpec>(&spec)) {
        out->mutable_line()->set_length_m(line->length_m);
        out->mutable_line()->set_speed_mps(line->speed_mps);
      } else {
        const auto& arc = std::get<control::ArcSegmentSpec>(spec);
        out->mutable_arc()->set_radius_m(arc.radius_m);
        out->mutable_arc()->set_turn_angle_rad(arc.turn_angle_rad);
        out->mutable_arc()->set_speed_mps(arc.speed_mps);
      }
    }
  }
}

absl::StatusOr<v1::ControllerConfig> EffectiveControllerConfig(const v1::ControllerConfig& config) {
  v1::ControllerConfig c = config;
  // Field by field, in the table's order: a derived default reads only
  // fields that are already filled and checked.
  for (const Parameter& p : ControllerParameters()) {
    SHIPCTL_RETURN_IF_ERROR(FillDefault(p, config, &c));
    SHIPCTL_RETURN_IF_ERROR(CheckRange(p, c));
  }

  // The rules across fields.
  absl::StatusOr<control::ShipParams> ship = ToShipParams(c.ship());
  if (!ship.ok()) return ship.status();
  SHIPCTL_RETURN_IF_ERROR(CheckSteppableShip(*ship));
  absl::StatusOr<control::InputBounds> bounds = ToInputBounds(c.bounds());
  if (!bounds.ok()) return bounds.status();
  SHIPCTL_RETURN_IF_ERROR(CheckSteppableBounds(*bounds, *ship));
  const v1::MpcConfig& m = c.mpc();
  if (m.control_horizon() > m.horizon()) {
    return absl::InvalidArgumentError(absl::StrCat("control horizon Nc (", m.control_horizon(),
                                                   ") must not exceed N (", m.horizon(), ")"));
  }
  if (m.drift_angle_reference() && m.linearization() != v1::LINEARIZATION_MODE_LTV) {
    return absl::InvalidArgumentError(
        "mpc.drift_angle_reference is for LINEARIZATION_MODE_LTV; the PAPER modes keep the "
        "paper's reference (the path tangent)");
  }
  // Each evaluation is a prediction over the horizon: bound the work per step.
  if (uint64_t{m.ga().population()} * m.ga().generations() > kMaxGaEvaluations) {
    return absl::InvalidArgumentError(
        absl::StrCat("mpc.ga: population x generations must be <= ", kMaxGaEvaluations, ", got ",
                     m.ga().population(), " x ", m.ga().generations()));
  }
  // Whatever the control library checks on top (Q not all zero; the rest
  // repeats the table's ranges).
  SHIPCTL_RETURN_IF_ERROR(ToPoseGateConfig(c).Validate());
  if (absl::Status s = ToMpcTuning(c).Validate(); !s.ok()) {
    return absl::InvalidArgumentError(absl::StrCat("mpc: ", s.message()));
  }
  return c;
}

control::MpcTuning ToMpcTuning(const v1::ControllerConfig& c) {
  control::MpcTuning t;
  const v1::MpcConfig& m = c.mpc();
  t.q = Vector3d(m.q().x(), m.q().y(), m.q().psi());
  t.r = Vector2d(m.r().surge(), m.r().yaw());
  t.terminal_weight = m.terminal_weight();
  t.reference_gain = m.reference_gain();
  t.rate_max = Vector2d(m.rate_max().surge_n(), m.rate_max().yaw_nm());
  t.bounds.min = ToVector(c.bounds().min());
  t.bounds.max = ToVector(c.bounds().max());
  return t;
}

control::PoseGateConfig ToPoseGateConfig(const v1::ControllerConfig& c) {
  constexpr double kDegToRad = 0.017453292519943295;
  const v1::PoseGateConfig& g = c.pose_gate();
  control::PoseGateConfig out;
  out.predict_from_estimate = c.observer() == v1::OBSERVER_KIND_EKF;
  out.position_gate_m = g.position_gate_m();
  out.position_gate_growth_mps = g.position_gate_growth_mps();
  out.heading_gate_rad = g.heading_gate_deg() * kDegToRad;
  out.heading_gate_growth_radps = g.heading_gate_growth_degps() * kDegToRad;
  out.reinitialize_after_s = g.reinitialize_after_s();
  out.max_speed_mps = g.max_speed_mps();
  out.max_yaw_rate_radps = g.max_yaw_rate_radps();
  return out;
}

namespace {

absl::StatusOr<std::unique_ptr<control::StateObserver>> BuildObserver(
    const v1::ControllerConfig& c, const control::ShipParams& ship) {
  if (c.observer() == v1::OBSERVER_KIND_EKF) {
    control::EkfObserverConfig e;
    e.ship = ship;
    e.position_sigma_m = c.ekf().position_sigma_m();
    e.heading_sigma_deg = c.ekf().heading_sigma_deg();
    e.measurement_noise = c.ekf().measurement_noise() == v1::MEASUREMENT_NOISE_MODE_ADAPTIVE
                              ? control::MeasurementNoise::kAdaptive
                              : control::MeasurementNoise::kFixed;
    e.noise_time_constant_s = c.ekf().noise_time_constant_s();
    e.max_position_sigma_m = c.ekf().max_position_sigma_m();
    e.max_heading_sigma_deg = c.ekf().max_heading_sigma_deg();
    e.velocity_process_sigma = c.ekf().velocity_process_sigma();
    e.yaw_rate_process_sigma = c.ekf().yaw_rate_process_sigma();
    e.disturbance_process_sigma = c.ekf().disturbance_process_sigma();
    e.current_process_sigma = c.ekf().current_process_sigma();
    e.estimate_current = c.ekf().estimate_current();
    e.surge_disturbance_process_sigma = c.ekf().surge_disturbance_process_sigma();
    e.initial_velocity_sigma = c.ekf().initial_velocity_sigma_mps();
    e.initial_yaw_rate_sigma = c.ekf().initial_yaw_rate_sigma_radps();
    e.initial_disturbance_sigma = c.ekf().initial_disturbance_sigma();
    e.initial_current_sigma = c.ekf().initial_current_sigma_mps();
    auto o = control::EkfObserver::Create(e);
    if (!o.ok()) return o.status();
    return std::unique_ptr<control::StateObserver>(std::move(*o));
  }
  control::DirectObserverConfig d;
  d.filter_time_constant_s = c.direct_observer().filter_time_constant_s();
  d.sample_time_s = c.sample_time_s();
  auto o = control::DirectObserver::Create(d);
  if (!o.ok()) return o.status();
  return std::unique_ptr<control::StateObserver>(std::move(*o));
}

}  // namespace

absl::StatusOr<std::unique_ptr<control::Controller>> BuildController(
    const v1::ControllerConfig& c, std::shared_ptr<const control::Reference> reference,
    const control::StateObserver** observer_out) {
  absl::StatusOr<control::ShipParams> ship = ToShipParams(c.ship());
  if (!ship.ok()) return ship.status();
  auto observer = BuildObserver(c, *ship);
  if (!observer.ok()) return observer.status();
  // The controller takes ownership of the object; its address stays. Handed
  // out only once the controller exists (a failed build frees the observer).
  const control::StateObserver* const observer_ptr = observer->get();
  if (observer_out != nullptr) *observer_out = nullptr;

  if (c.kind() == v1::CONTROLLER_KIND_LOS_PID) {
    // Without a path every step's reference_preview (N = mpc.horizon poses)
    // is the reference; the controller needs two of them for the speed.
    if (reference == nullptr && c.mpc().horizon() < 2) {
      return absl::InvalidArgumentError(absl::StrCat(
          "the LOS+PID controller without a path reads each step's reference_preview of "
          "N = mpc.horizon poses and needs N >= 2, got ",
          c.mpc().horizon()));
    }
    control::LosPidConfig l;
    l.ship = *ship;
    l.bounds = ToMpcTuning(c).bounds;
    l.sample_time_s = c.sample_time_s();
    l.lookahead_m = c.los_pid().lookahead_m();
    l.heading_kp = c.los_pid().heading_kp();
    l.heading_ki = c.los_pid().heading_ki();
    l.heading_kd = c.los_pid().heading_kd();
    l.surge_kp = c.los_pid().surge_kp();
    l.surge_ki = c.los_pid().surge_ki();
    l.along_track_gain = c.los_pid().along_track_gain();
    l.max_speed_correction = c.los_pid().max_speed_correction_mps();
    l.feedforward_lead_s = c.los_pid().feedforward_lead_s();
    l.cross_track_integral_gain = c.los_pid().cross_track_integral_gain();
    l.compensate_current = c.los_pid().compensate_current();
    l.gate = ToPoseGateConfig(c);
    auto ctl = control::LosPidController::Create(l, std::move(*observer), std::move(reference));
    if (!ctl.ok()) return ctl.status();
    if (observer_out != nullptr) *observer_out = observer_ptr;
    return std::unique_ptr<control::Controller>(std::move(*ctl));
  }

  control::MpcConfig m;
  m.prediction.ship = *ship;
  m.prediction.sample_time_s = c.sample_time_s();
  m.prediction.horizon = static_cast<int>(c.mpc().horizon());
  m.prediction.control_horizon = static_cast<int>(c.mpc().control_horizon());
  switch (c.mpc().linearization()) {
    case v1::LINEARIZATION_MODE_PAPER:
      m.prediction.mode = control::LinearizationMode::kPaper;
      break;
    case v1::LINEARIZATION_MODE_PAPER_JACOBIAN:
      m.prediction.mode = control::LinearizationMode::kPaperJacobian;
      break;
    default:
      m.prediction.mode = control::LinearizationMode::kLtv;
  }
  m.tuning = ToMpcTuning(c);
  m.solver =
      c.mpc().solver() == v1::SOLVER_KIND_GA ? control::SolverKind::kGa : control::SolverKind::kQp;
  m.qp.max_iterations = static_cast<int>(c.mpc().qp().max_iterations());
  m.ga.population = static_cast<int>(c.mpc().ga().population());
  m.ga.generations = static_cast<int>(c.mpc().ga().generations());
  m.ga.seed = c.mpc().ga().seed();
  m.compensate = c.estimator().compensate();
  m.drift_angle_reference = c.mpc().drift_angle_reference();
  m.prediction.course_fade_speed_mps = c.mpc().course_fade_speed_mps();
  m.gate = ToPoseGateConfig(c);

  std::unique_ptr<control::DisturbanceEstimator> estimator;
  std::unique_ptr<control::DelayCompensatedEstimator> delayed;
  if (c.observer() != v1::OBSERVER_KIND_EKF && c.estimator().delay_compensated()) {
    control::DelayCompensatedEstimatorConfig dc;
    dc.ship = *ship;
    dc.observer_time_constant_s = c.direct_observer().filter_time_constant_s();
    dc.lowpass_time_constant_s = c.estimator().lowpass_time_constant_s();
    dc.slope_time_constant_s = c.estimator().slope_time_constant_s();
    if (absl::Status s = dc.Validate(); !s.ok()) return s;
    delayed = std::make_unique<control::DelayCompensatedEstimator>(dc);
  } else if (c.observer() != v1::OBSERVER_KIND_EKF) {
    control::DisturbanceEstimatorConfig dc;
    dc.ship = *ship;
    dc.lowpass_time_constant_s = c.estimator().lowpass_time_constant_s();
    // The paper's estimator is Euler-discretised (eq. 13); LTV mode uses the exact one.
    dc.discretization = m.prediction.mode != control::LinearizationMode::kLtv
                            ? control::DisturbanceEstimatorConfig::Discretization::kEuler
                            : control::DisturbanceEstimatorConfig::Discretization::kExact;
    if (absl::Status s = dc.Validate(); !s.ok()) return s;
    estimator = std::make_unique<control::DisturbanceEstimator>(dc);
  }
  auto ctl = control::MpcController::Create(m, std::move(*observer), std::move(estimator),
                                            std::move(reference), std::move(delayed));
  if (!ctl.ok()) return ctl.status();
  if (observer_out != nullptr) *observer_out = observer_ptr;
  return std::unique_ptr<control::Controller>(std::move(*ctl));
}

}  // namespace shipctl
