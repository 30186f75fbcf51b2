#include "sim/runner.h"

#include <unistd.h>

#include <chrono>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <numbers>
#include <optional>
#include <thread>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "config/config_convert.h"
#include "control/angles.h"
#include "google/protobuf/util/json_util.h"

#include "sim/manoeuvre.h"
#include "sim/scenario.h"

namespace shipctl::sim {
namespace {

using control::Vector2d;
using control::Vector3d;
using control::Vector6d;
using Clock = std::chrono::steady_clock;

constexpr double kRadToDeg = 180.0 / std::numbers::pi;

// The CSV's identification columns t_s,x_m,y_m,psi_rad,surge_n,yaw_nm (and
// the newline): the pose as measured, the input as the plant applied it.
std::string IdentificationColumns(double t, const control::PoseMeasurement& z,
                                  const Vector2d& held) {
  const std::string pose =
      z.valid ? absl::StrFormat("%.6f,%.6f,%.8f", z.pose[0], z.pose[1], z.pose[2]) : ",,";
  return absl::StrFormat("%.3f,%s,%.3f,%.3f\n", t, pose, held[0], held[1]);
}

void Score(TrackingMetrics& m, double pos_err, double psi_err_deg, const Vector2d& d_err,
           const Vector2d& d_true, const Vector3d& nu_err, double step_us, double rtt_us,
           bool remote, bool violation, bool fallback) {
  m.position_error_m.Add(pos_err);
  m.heading_error_deg.Add(psi_err_deg);
  for (int c = 0; c < 2; ++c) {
    m.disturbance_error[c].Add(d_err[c]);
    m.disturbance[c].Add(d_true[c]);
  }
  for (int c = 0; c < 3; ++c) m.velocity_error[c].Add(nu_err[c]);
  m.step_time_us.Add(step_us);
  if (remote) m.rtt_us.Add(rtt_us);
  m.bound_violations += violation ? 1 : 0;
  m.fallbacks += fallback ? 1 : 0;
  ++m.steps;
}

}  // namespace

absl::StatusOr<RunResult> RunClosedLoop(const v1::Scenario& scenario, ControlLink& link,
                                        const RunOptions& options) {
  absl::StatusOr<World> world = BuildWorld(scenario);
  if (!world.ok()) return world.status();
  absl::StatusOr<std::shared_ptr<const control::Reference>> ref = ToReference(scenario.path());
  if (!ref.ok()) return ref.status();
  absl::StatusOr<control::InputBounds> bounds = ToInputBounds(scenario.controller().bounds());
  if (!bounds.ok()) return bounds.status();

  RunResult result;
  result.scenario = scenario;
  result.remote = link.remote();

  // An open-loop manoeuvre (scenario.manoeuvre) takes the controller's place.
  std::optional<ZigZagManoeuvre> manoeuvre;
  if (scenario.has_manoeuvre()) {
    absl::StatusOr<ZigZagManoeuvre> m = ZigZagManoeuvre::Create(scenario.manoeuvre());
    if (!m.ok()) return m.status();
    manoeuvre = *std::move(m);
  } else if (*ref == nullptr) {
    return absl::InvalidArgumentError("scenario: the path is empty");
  }

  shipctl::v1::CreateSessionRequest create;
  *create.mutable_config() = scenario.controller();
  *create.mutable_path() = scenario.path();
  *create.mutable_initial_pose() = scenario.initial_pose();
  create.set_start_time_s(0.0);
  create.set_label(scenario.name());
  if (!manoeuvre.has_value()) {
    absl::StatusOr<shipctl::v1::CreateSessionResponse> created = link.CreateSession(create);
    if (!created.ok()) return created.status();
    result.session_id = created->session_id();
    result.effective_config = created->effective_config();
  } else {
    result.effective_config = scenario.controller();
  }

  std::ofstream csv;
  if (!options.csv_path.empty()) {
    csv.open(options.csv_path);
    if (!csv) return absl::NotFoundError(absl::StrCat("cannot write ", options.csv_path));
    csv << "t,x,y,psi,u,v,r,x_ref,y_ref,psi_ref,u_hat,v_hat,r_hat,d_u,d_r,d_hat_u,d_hat_r,"
           "tau_u,tau_r,u_mpc_u,u_mpc_r,tau_u_min,tau_u_max,tau_r_min,tau_r_max,pos_err,psi_err,"
           // The identification log (ship_identify): the measured pose (empty
           // when the sample is missing) and the input the plant applied.
           "t_s,x_m,y_m,psi_rad,surge_n,yaw_nm\n";
  }

  const double ta = scenario.controller().sample_time_s();
  const int substeps = static_cast<int>(scenario.rk4_substeps());
  const int64_t steps = static_cast<int64_t>(std::floor(scenario.duration_s() / ta + 1e-9)) + 1;
  const double metrics_start = scenario.metrics_start_s();
  // Bounds are compared with a relative tolerance: the QP's own feasibility tolerance.
  const Vector2d tol = 1e-7 * (bounds->max - bounds->min);
  const bool tty = options.progress && isatty(STDERR_FILENO);
  const auto wall_start = Clock::now();
  auto last_progress = wall_start;

  for (int64_t k = 0; k < steps; ++k) {
    const double t = static_cast<double>(k) * ta;
    if (options.realtime_factor > 0) {
      std::this_thread::sleep_until(
          wall_start + std::chrono::duration_cast<Clock::duration>(
                           std::chrono::duration<double>(t / options.realtime_factor)));
    }
    const Vector6d x = world->plant->state();
    absl::StatusOr<control::PoseMeasurement> z = world->sensor->Measure(t, x.head<3>());
    if (!z.ok()) return z.status();

    if (manoeuvre.has_value()) {
      const Vector2d input =
          manoeuvre->Input(t, z->valid ? std::optional<double>(z->pose[2]) : std::nullopt);
      absl::StatusOr<Vector2d> held =
          world->plant->Advance(input, ta, substeps, *world->disturbance, t);
      if (!held.ok()) return held.status();
      ++result.all.steps;
      if (t >= metrics_start) ++result.window.steps;
      if (csv.is_open()) {
        const Vector2d d_true = world->disturbance->Force(t);
        csv << absl::StrFormat(
            "%.3f,%.6f,%.6f,%.6f,%.6f,%.6f,%.6f,nan,nan,nan,nan,nan,nan,"
            "%.3f,%.3f,nan,nan,%.3f,%.3f,nan,nan,%.1f,%.1f,%.1f,%.1f,nan,nan,",
            t, x[0], x[1], x[2], x[3], x[4], x[5], d_true[0], d_true[1], input[0], input[1],
            bounds->min[0], bounds->max[0], bounds->min[1], bounds->max[1]);
        csv << IdentificationColumns(t, *z, *held);
      }
      continue;
    }

    shipctl::v1::StepRequest req;
    req.set_seq(static_cast<uint64_t>(k));
    req.set_t_s(t);
    req.set_pose_missing(!z->valid);
    if (z->valid) *req.mutable_pose() = ToPose(z->pose);
    const auto sent = Clock::now();
    absl::StatusOr<shipctl::v1::StepReply> reply = link.Step(req);
    const double rtt_us = std::chrono::duration<double, std::micro>(Clock::now() - sent).count();
    if (!reply.ok()) {
      return absl::Status(reply.status().code(), absl::StrCat("step ", k, " at t = ", t,
                                                              " s: ", reply.status().message()));
    }

    // Score against the truth at t_k.
    const control::ReferenceSample rs = (*ref)->Sample(t);
    const double pos_err = std::hypot(x[0] - rs.pose[0], x[1] - rs.pose[1]);
    const double psi_err = control::WrapToPi(x[2] - rs.pose[2]);
    const Vector2d d_true = world->disturbance->Force(t);
    const Vector2d d_hat = ToVector(reply->d_hat());
    const Vector3d nu_hat(reply->nu_hat().u_mps(), reply->nu_hat().v_mps(),
                          reply->nu_hat().r_radps());
    const Vector3d nu_err = nu_hat - x.tail<3>();
    const Vector2d applied = ToVector(reply->applied());
    const bool violation = !applied.allFinite() || !bounds->Contains(applied, tol.maxCoeff());
    Score(result.all, pos_err, psi_err * kRadToDeg, d_hat - d_true, d_true, nu_err,
          reply->compute_time_us(), rtt_us, link.remote(), violation, reply->fallback());
    if (t >= metrics_start) {
      Score(result.window, pos_err, psi_err * kRadToDeg, d_hat - d_true, d_true, nu_err,
            reply->compute_time_us(), rtt_us, link.remote(), violation, reply->fallback());
    }
    for (TrackingMetrics* m : {&result.all, &result.window}) {
      if (m == &result.window && t < metrics_start) continue;
      m->pose_rejections += reply->pose_rejected() ? 1 : 0;
      m->estimate_resets += reply->estimates_reset() ? 1 : 0;
    }
    absl::StatusOr<Vector2d> held =
        world->plant->Advance(applied, ta, substeps, *world->disturbance, t);
    if (!held.ok()) return held.status();
    if (csv.is_open()) {
      csv << absl::StrFormat(
          "%.3f,%.6f,%.6f,%.6f,%.6f,%.6f,%.6f,%.6f,%.6f,%.6f,%.6f,%.6f,%.6f,%.3f,%.3f,%.3f,%.3f,"
          "%.3f,%.3f,%.3f,%.3f,%.1f,%.1f,%.1f,%.1f,%.6f,%.6f,",
          t, x[0], x[1], x[2], x[3], x[4], x[5], rs.pose[0], rs.pose[1], rs.pose[2], nu_hat[0],
          nu_hat[1], nu_hat[2], d_true[0], d_true[1], d_hat[0], d_hat[1], applied[0], applied[1],
          reply->mpc_control().surge_n(), reply->mpc_control().yaw_nm(), bounds->min[0],
          bounds->max[0], bounds->min[1], bounds->max[1], pos_err, psi_err);
      csv << IdentificationColumns(t, *z, *held);
    }

    if (tty && Clock::now() - last_progress > std::chrono::milliseconds(250)) {
      last_progress = Clock::now();
      const double wall = std::chrono::duration<double>(last_progress - wall_start).count();
      std::fprintf(stderr, "\r  t = %7.1f / %.1f s   %8.0f steps/s ", t, scenario.duration_s(),
                   static_cast<double>(k + 1) / wall);
    }
  }
  if (tty) std::fprintf(stderr, "\r%60s\r", "");
  result.wall_time_s = std::chrono::duration<double>(Clock::now() - wall_start).count();
  if (!manoeuvre.has_value()) {
    if (absl::Status s = link.CloseSession(); !s.ok()) return s;
  }
  return result;
}

namespace {

std::string PercentilesJson(const LatencySamples& s) {
  const Percentiles p = s.Compute();
  return absl::StrFormat("{\"p50\": %.3f, \"p99\": %.3f, \"max\": %.3f}", p.p50, p.p99, p.max);
}

// %.17g keeps every bit, so two reports compare exactly.
std::string Num(double v) { return absl::StrFormat("%.17g", v); }

void AppendWindow(const TrackingMetrics& m, const std::string& suffix, bool remote,
                  std::string* out) {
  absl::StrAppend(out, "  \"position_rms_m", suffix, "\": ", Num(m.position_error_m.rms()), ",\n");
  absl::StrAppend(out, "  \"position_max_m", suffix, "\": ", Num(m.position_error_m.max()), ",\n");
  absl::StrAppend(out, "  \"heading_rms_deg", suffix, "\": ", Num(m.heading_error_deg.rms()),
                  ",\n");
  absl::StrAppend(out, "  \"heading_max_deg", suffix, "\": ", Num(m.heading_error_deg.max()),
                  ",\n");
  absl::StrAppend(out, "  \"bound_violations", suffix, "\": ", m.bound_violations, ",\n");
  absl::StrAppend(out, "  \"fallbacks", suffix, "\": ", m.fallbacks, ",\n");
  absl::StrAppend(out, "  \"pose_rejections", suffix, "\": ", m.pose_rejections, ",\n");
  absl::StrAppend(out, "  \"estimate_resets", suffix, "\": ", m.estimate_resets, ",\n");
  absl::StrAppend(out, "  \"disturbance_rms_error", suffix,
                  "\": {\"surge_n\": ", Num(m.disturbance_error[0].rms()),
                  ", \"yaw_nm\": ", Num(m.disturbance_error[1].rms()), "},\n");
  absl::StrAppend(out, "  \"disturbance_rms", suffix,
                  "\": {\"surge_n\": ", Num(m.disturbance[0].rms()),
                  ", \"yaw_nm\": ", Num(m.disturbance[1].rms()), "},\n");
  absl::StrAppend(out, "  \"velocity_rms_error", suffix,
                  "\": {\"u_mps\": ", Num(m.velocity_error[0].rms()),
                  ", \"v_mps\": ", Num(m.velocity_error[1].rms()),
                  ", \"r_radps\": ", Num(m.velocity_error[2].rms()), "},\n");
  absl::StrAppend(out, "  \"steps", suffix, "\": ", m.steps, ",\n");
  absl::StrAppend(out, "  \"step_time_us", suffix, "\": ", PercentilesJson(m.step_time_us), ",\n");
  if (remote) absl::StrAppend(out, "  \"rtt_us", suffix, "\": ", PercentilesJson(m.rtt_us), ",\n");
}

const char* KindName(const shipctl::v1::ControllerConfig& c) {
  return c.kind() == shipctl::v1::CONTROLLER_KIND_LOS_PID ? "los_pid" : "mpc";
}
const char* ModeName(const shipctl::v1::ControllerConfig& c) {
  if (c.kind() == shipctl::v1::CONTROLLER_KIND_LOS_PID) return "none";
  switch (c.mpc().linearization()) {
    case shipctl::v1::LINEARIZATION_MODE_PAPER:
      return "paper";
    case shipctl::v1::LINEARIZATION_MODE_PAPER_JACOBIAN:
      return "paper_jacobian";
    default:
      return "ltv";
  }
}
const char* ObserverName(const shipctl::v1::ControllerConfig& c) {
  return c.observer() == shipctl::v1::OBSERVER_KIND_EKF ? "ekf" : "direct";
}
const char* SolverName(const shipctl::v1::ControllerConfig& c) {
  if (c.kind() == shipctl::v1::CONTROLLER_KIND_LOS_PID) return "none";
  return c.mpc().solver() == shipctl::v1::SOLVER_KIND_GA ? "ga" : "qp";
}

}  // namespace

std::string ReportJson(const RunResult& r) {
  std::string out = "{\n";
  absl::StrAppend(&out, "  \"scenario\": \"", r.scenario.name(), "\",\n");
  absl::StrAppend(&out, "  \"seed\": ", r.scenario.seed(), ",\n");
  absl::StrAppend(&out, "  \"metrics_start_s\": ", Num(r.scenario.metrics_start_s()), ",\n");
  absl::StrAppend(&out, "  \"remote\": ", r.remote ? "true" : "false", ",\n");
  const shipctl::v1::ControllerConfig& c = r.effective_config;
  absl::StrAppend(&out, "  \"controller\": {\"kind\": \"", KindName(c), "\", \"mode\": \"",
                  ModeName(c), "\", \"observer\": \"", ObserverName(c), "\", \"solver\": \"",
                  SolverName(c), "\"},\n");
  AppendWindow(r.window, "", r.remote, &out);
  AppendWindow(r.all, "_all", r.remote, &out);
  std::string config_json;
  google::protobuf::util::JsonPrintOptions jo;
  jo.always_print_primitive_fields = true;
  jo.preserve_proto_field_names = true;
  (void)google::protobuf::util::MessageToJsonString(c, &config_json, jo);
  absl::StrAppend(&out, "  \"wall_time_s\": ", Num(r.wall_time_s), ",\n");
  absl::StrAppend(&out, "  \"effective_config\": ", config_json, "\n}\n");
  return out;
}

std::string MetricsTable(const RunResult& r) {
  const TrackingMetrics& w = r.window;
  const TrackingMetrics& a = r.all;
  const shipctl::v1::ControllerConfig& c = r.effective_config;
  std::string out = absl::StrFormat(
      "scenario %s  controller %s/%s  observer %s  solver %s  N=%d Nc=%d Ta=%.2fs  %s\n",
      r.scenario.name(), KindName(c), ModeName(c), ObserverName(c), SolverName(c),
      c.mpc().horizon(), c.mpc().control_horizon(), c.sample_time_s(),
      r.remote ? "remote" : "in-process");
  absl::StrAppendFormat(&out, "%-28s %14s %14s\n", "metric",
                        absl::StrFormat("t>=%.0fs", r.scenario.metrics_start_s()), "whole run");
  auto row = [&](const char* name, double v1, double v2) {
    absl::StrAppendFormat(&out, "%-28s %14.4f %14.4f\n", name, v1, v2);
  };
  row("position RMS (m)", w.position_error_m.rms(), a.position_error_m.rms());
  row("position max (m)", w.position_error_m.max(), a.position_error_m.max());
  row("heading RMS (deg)", w.heading_error_deg.rms(), a.heading_error_deg.rms());
  row("d_hat RMS err surge (N)", w.disturbance_error[0].rms(), a.disturbance_error[0].rms());
  row("d_hat RMS err yaw (N m)", w.disturbance_error[1].rms(), a.disturbance_error[1].rms());
  row("d RMS surge (N)", w.disturbance[0].rms(), a.disturbance[0].rms());
  row("d RMS yaw (N m)", w.disturbance[1].rms(), a.disturbance[1].rms());
  row("u_hat RMS err (m/s)", w.velocity_error[0].rms(), a.velocity_error[0].rms());
  row("v_hat RMS err (m/s)", w.velocity_error[1].rms(), a.velocity_error[1].rms());
  row("r_hat RMS err (rad/s)", w.velocity_error[2].rms(), a.velocity_error[2].rms());
  row("bound violations", static_cast<double>(w.bound_violations),
      static_cast<double>(a.bound_violations));
  row("solver fallbacks", static_cast<double>(w.fallbacks), static_cast<double>(a.fallbacks));
  row("pose fixes rejected", static_cast<double>(w.pose_rejections),
      static_cast<double>(a.pose_rejections));
  row("estimate resets", static_cast<double>(w.estimate_resets),
      static_cast<double>(a.estimate_resets));
  row("steps", static_cast<double>(w.steps), static_cast<double>(a.steps));
  row("step time p50 (us)", w.step_time_us.Compute().p50, a.step_time_us.Compute().p50);
  if (r.remote) row("round trip p50 (us)", w.rtt_us.Compute().p50, a.rtt_us.Compute().p50);
  return out;
}

}  // namespace shipctl::sim
