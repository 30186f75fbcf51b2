#include "sim/froude_scaling.h"

#include <cmath>

#include "absl/status/status.h"
#include "absl/strings/match.h"
#include "absl/strings/str_cat.h"

#include "config/parameters.h"
#include "sim/scenario.h"

namespace shipctl::sim {
namespace {

// The factor of a quantity of dimension length^a time^b mass^c under Froude
// scaling: length x lambda, time x sqrt(lambda), mass x lambda^3.
class Factors {
 public:
  explicit Factors(double lambda) : lambda_(lambda) {}
  double Of(double length, double time, double mass) const {
    return std::pow(lambda_, length + 0.5 * time + 3 * mass);
  }
  double length() const { return Of(1, 0, 0); }
  double time() const { return Of(0, 1, 0); }
  double speed() const { return Of(1, -1, 0); }
  double rate() const { return Of(0, -1, 0); }  // rad/s, 1/s
  double force() const { return Of(1, -2, 1); }
  double moment() const { return Of(2, -2, 1); }

 private:
  double lambda_;
};

absl::Status CheckRatio(double length_ratio) {
  if (!std::isfinite(length_ratio) || length_ratio <= 0) {
    return absl::InvalidArgumentError(
        absl::StrCat("length_ratio must be finite and > 0, got ", length_ratio));
  }
  return absl::OkStatus();
}

void ScalePose(const Factors& f, shipctl::v1::Pose* p) {
  p->set_x_m(p->x_m() * f.length());
  p->set_y_m(p->y_m() * f.length());
}

void ScaleInput(const Factors& f, shipctl::v1::Input* in) {
  in->set_surge_n(in->surge_n() * f.force());
  in->set_yaw_nm(in->yaw_nm() * f.moment());
}

void ScaleBounds(const Factors& f, shipctl::v1::InputBounds* b) {
  if (b->has_min()) ScaleInput(f, b->mutable_min());
  if (b->has_max()) ScaleInput(f, b->mutable_max());
}

void ScaleShip(const Factors& f, shipctl::v1::ShipParameters* s) {
  const double mass = f.Of(0, 0, 1), inertia = f.Of(2, 0, 1), mass_length = f.Of(1, 0, 1);
  s->set_m11_kg(s->m11_kg() * mass);
  s->set_m22_kg(s->m22_kg() * mass);
  s->set_m33_kgm2(s->m33_kgm2() * inertia);
  s->set_m23_kgm(s->m23_kgm() * mass_length);
  // Linear damping: force per speed (kg/s), moment per yaw rate (kg m^2/s),
  // the couplings force per yaw rate and moment per speed (kg m/s).
  s->set_d11_kgps(s->d11_kgps() * f.Of(0, -1, 1));
  s->set_d22_kgps(s->d22_kgps() * f.Of(0, -1, 1));
  s->set_d33_kgm2ps(s->d33_kgm2ps() * f.Of(2, -1, 1));
  s->set_d23_kgmps(s->d23_kgmps() * f.Of(1, -1, 1));
  s->set_d32_kgmps(s->d32_kgmps() * f.Of(1, -1, 1));
  // Quadratic damping: force per speed^2 (kg/m), moment per yaw rate^2 (kg m^2).
  s->set_du_quad_kgpm(s->du_quad_kgpm() * f.Of(-1, 0, 1));
  s->set_dv_quad_kgpm(s->dv_quad_kgpm() * f.Of(-1, 0, 1));
  s->set_dr_quad_kgm2(s->dr_quad_kgm2() * f.Of(2, 0, 1));
}

void ScalePath(const Factors& f, shipctl::v1::PathSpec* p) {
  if (p->has_start()) ScalePose(f, p->mutable_start());
  p->set_start_time_s(p->start_time_s() * f.time());
  for (shipctl::v1::PathSegment& s : *p->mutable_segments()) {
    if (s.has_line()) {
      s.mutable_line()->set_length_m(s.line().length_m() * f.length());
      s.mutable_line()->set_speed_mps(s.line().speed_mps() * f.speed());
    } else if (s.has_arc()) {
      s.mutable_arc()->set_radius_m(s.arc().radius_m() * f.length());
      s.mutable_arc()->set_speed_mps(s.arc().speed_mps() * f.speed());
    }
  }
  for (shipctl::v1::Waypoint& w : *p->mutable_waypoints()) {
    w.set_t_s(w.t_s() * f.time());
    w.set_x_m(w.x_m() * f.length());
    w.set_y_m(w.y_m() * f.length());
  }
}

// The vessel's own figures that a configuration may leave to the table: the
// paper's ship, its bounds and the default sample time. They are the vessel,
// not sized by it, so they are written out before scaling, by the table's
// own rule (FillDefault: all six of the diagonal model or none, all of the
// bounds or none); a default sized by the vessel is not.
absl::Status FillVesselDefaults(shipctl::v1::ControllerConfig* c) {
  const shipctl::v1::ControllerConfig given = *c;
  for (const Parameter& p : ControllerParameters()) {
    if (absl::StartsWith(p.path, "ship.") || absl::StartsWith(p.path, "bounds.") ||
        p.path == "sample_time_s") {
      if (absl::Status s = FillDefault(p, given, c); !s.ok()) return s;
    }
  }
  return absl::OkStatus();
}

absl::Status ScaleController(const Factors& f, shipctl::v1::ControllerConfig* c) {
  if (absl::Status s = FillVesselDefaults(c); !s.ok()) return s;
  ScaleShip(f, c->mutable_ship());
  c->set_sample_time_s(c->sample_time_s() * f.time());
  ScaleBounds(f, c->mutable_bounds());
  c->set_max_step_gap_s(c->max_step_gap_s() * f.time());
  if (c->has_mpc()) {
    shipctl::v1::MpcConfig* m = c->mutable_mpc();
    // The objective keeps its value: q e^2 with e x lambda, r du^2 with du x
    // the force's or the moment's factor.
    if (m->has_q()) {
      m->mutable_q()->set_x(m->q().x() / (f.length() * f.length()));
      m->mutable_q()->set_y(m->q().y() / (f.length() * f.length()));
    }
    if (m->has_r()) {
      m->mutable_r()->set_surge(m->r().surge() / (f.force() * f.force()));
      m->mutable_r()->set_yaw(m->r().yaw() / (f.moment() * f.moment()));
    }
    if (m->has_rate_max()) ScaleInput(f, m->mutable_rate_max());
    m->set_course_fade_speed_mps(m->course_fade_speed_mps() * f.speed());
  }
  if (c->has_direct_observer()) {
    c->mutable_direct_observer()->set_filter_time_constant_s(
        c->direct_observer().filter_time_constant_s() * f.time());
  }
  if (c->has_ekf()) {
    shipctl::v1::EkfConfig* e = c->mutable_ekf();
    if (e->initial_disturbance_sigma() != 0) {
      return absl::InvalidArgumentError(
          "controller.ekf.initial_disturbance_sigma has no Froude-scaled value (one figure for a "
          "force and a moment); leave it to its default");
    }
    // A random walk's sigma is per sqrt(s).
    const double per_root_s = 1 / std::sqrt(f.time());
    e->set_position_sigma_m(e->position_sigma_m() * f.length());
    e->set_max_position_sigma_m(e->max_position_sigma_m() * f.length());
    e->set_velocity_process_sigma(e->velocity_process_sigma() * f.speed() * per_root_s);
    e->set_yaw_rate_process_sigma(e->yaw_rate_process_sigma() * f.rate() * per_root_s);
    e->set_disturbance_process_sigma(e->disturbance_process_sigma() * f.moment() * per_root_s);
    e->set_surge_disturbance_process_sigma(e->surge_disturbance_process_sigma() * f.force() *
                                           per_root_s);
    e->set_current_process_sigma(e->current_process_sigma() * f.speed() * per_root_s);
    e->set_initial_velocity_sigma_mps(e->initial_velocity_sigma_mps() * f.speed());
    e->set_initial_yaw_rate_sigma_radps(e->initial_yaw_rate_sigma_radps() * f.rate());
    if (e->has_initial_current_sigma_mps()) {
      e->set_initial_current_sigma_mps(e->initial_current_sigma_mps() * f.speed());
    }
    e->set_noise_time_constant_s(e->noise_time_constant_s() * f.time());
  }
  if (c->has_estimator()) {
    c->mutable_estimator()->set_lowpass_time_constant_s(c->estimator().lowpass_time_constant_s() *
                                                        f.time());
    c->mutable_estimator()->set_slope_time_constant_s(c->estimator().slope_time_constant_s() *
                                                      f.time());
  }
  if (c->has_los_pid()) {
    shipctl::v1::LosPidConfig* l = c->mutable_los_pid();
    if (l->cross_track_integral_gain() != 0) {
      return absl::InvalidArgumentError(
          "controller.los_pid.cross_track_integral_gain has no Froude-scaled value here; leave "
          "it to its default");
    }
    l->set_lookahead_m(l->lookahead_m() * f.length());
    l->set_heading_kp(l->heading_kp() * f.moment());             // N m / rad
    l->set_heading_ki(l->heading_ki() * f.moment() * f.rate());  // N m / (rad s)
    l->set_heading_kd(l->heading_kd() * f.moment() * f.time());  // N m s / rad
    l->set_surge_kp(l->surge_kp() * f.force() / f.speed());      // N / (m/s)
    l->set_surge_ki(l->surge_ki() * f.force() / f.length());     // N / m
    l->set_along_track_gain(l->along_track_gain() * f.rate());   // (m/s) / m
    if (l->has_max_speed_correction_mps()) {
      l->set_max_speed_correction_mps(l->max_speed_correction_mps() * f.speed());
    }
    if (l->has_feedforward_lead_s()) l->set_feedforward_lead_s(l->feedforward_lead_s() * f.time());
  }
  if (c->has_pose_gate()) {
    shipctl::v1::PoseGateConfig* g = c->mutable_pose_gate();
    g->set_position_gate_m(g->position_gate_m() * f.length());
    g->set_position_gate_growth_mps(g->position_gate_growth_mps() * f.speed());
    g->set_heading_gate_growth_degps(g->heading_gate_growth_degps() * f.rate());
    g->set_reinitialize_after_s(g->reinitialize_after_s() * f.time());
    g->set_max_speed_mps(g->max_speed_mps() * f.speed());
    g->set_max_yaw_rate_radps(g->max_yaw_rate_radps() * f.rate());
  }
  return absl::OkStatus();
}

}  // namespace

absl::StatusOr<shipctl::v1::ShipParameters> FroudeScaled(const shipctl::v1::ShipParameters& ship,
                                                         double length_ratio) {
  if (absl::Status s = CheckRatio(length_ratio); !s.ok()) return s;
  shipctl::v1::ShipParameters out = ship;
  ScaleShip(Factors(length_ratio), &out);
  return out;
}

absl::StatusOr<v1::Scenario> FroudeScaled(const v1::Scenario& scenario, double length_ratio) {
  if (absl::Status s = CheckRatio(length_ratio); !s.ok()) return s;
  const Factors f(length_ratio);
  v1::Scenario out = scenario;
  if (out.has_plant()) ScaleShip(f, out.mutable_plant());
  if (out.has_plant_saturation()) ScaleBounds(f, out.mutable_plant_saturation());
  if (out.has_initial_pose()) ScalePose(f, out.mutable_initial_pose());
  if (out.has_initial_velocity()) {
    shipctl::v1::Velocity* v = out.mutable_initial_velocity();
    v->set_u_mps(v->u_mps() * f.speed());
    v->set_v_mps(v->v_mps() * f.speed());
    v->set_r_radps(v->r_radps() * f.rate());
  }
  out.set_duration_s(out.duration_s() * f.time());
  // Unset is a time too (kDefaultMetricsStartS), which scales.
  out.set_metrics_start_s(
      (out.has_metrics_start_s() ? out.metrics_start_s() : kDefaultMetricsStartS) * f.time());
  if (out.has_path()) ScalePath(f, out.mutable_path());
  for (v1::Disturbance& d : *out.mutable_disturbances()) {
    switch (d.kind_case()) {
      case v1::Disturbance::kPaper:
        return absl::InvalidArgumentError(
            "the paper's disturbance has no Froude-scaled form (a fixed function of time in the "
            "paper's units); use wave_drift or constant");
      case v1::Disturbance::kCurrent: {
        v1::OceanCurrent* c = d.mutable_current();
        c->set_speed_mps(c->speed_mps() * f.speed());
        c->set_speed_sigma_mps(c->speed_sigma_mps() * f.speed());
        c->set_speed_time_constant_s(c->speed_time_constant_s() * f.time());
        c->set_direction_time_constant_s(c->direction_time_constant_s() * f.time());
        break;
      }
      case v1::Disturbance::kWaveDrift: {
        v1::WaveDrift* w = d.mutable_wave_drift();
        w->set_time_constant_s(w->time_constant_s() * f.time());
        if (w->has_sigma()) ScaleInput(f, w->mutable_sigma());
        break;
      }
      case v1::Disturbance::kConstant:
        if (d.constant().has_force()) ScaleInput(f, d.mutable_constant()->mutable_force());
        break;
      case v1::Disturbance::KIND_NOT_SET:
        break;
    }
  }
  if (out.has_sensors()) {
    v1::SensorConfig* s = out.mutable_sensors();
    s->set_gnss_sigma_m(s->gnss_sigma_m() * f.length());
    s->set_gnss_bias_sigma_m(s->gnss_bias_sigma_m() * f.length());
    s->set_gnss_bias_time_constant_s(s->gnss_bias_time_constant_s() * f.time());
    s->set_compass_bias_time_constant_s(s->compass_bias_time_constant_s() * f.time());
    s->set_outlier_min_m(s->outlier_min_m() * f.length());
    s->set_outlier_max_m(s->outlier_max_m() * f.length());
  }
  // Always: even an absent controller is a vessel (the paper's ship).
  if (absl::Status s = ScaleController(f, out.mutable_controller()); !s.ok()) return s;
  for (v1::ZigZagPhase& p : *out.mutable_manoeuvre()->mutable_phases()) {
    p.set_start_s(p.start_s() * f.time());
    p.set_surge_n(p.surge_n() * f.force());
    p.set_yaw_nm(p.yaw_nm() * f.moment());
  }
  if (!scenario.has_manoeuvre()) out.clear_manoeuvre();
  return out;
}

}  // namespace shipctl::sim
