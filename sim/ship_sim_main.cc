// ship_sim: runs a scenario in closed loop, either against a ship_server
// (--server=HOST:PORT, over a Control stream) or in-process (--in_process,
// the same Session code linked directly), and reports tracking metrics.
//
//   ship_sim --scenario=sim/scenarios/paper.textproto --in_process
//            --report_json=out/r.json --csv=out/r.csv --plot_dir=out/plots
//   ship_sim --scenario=sim/scenarios/otter_circle.textproto
//            --vessel=sim/vessels/otter.textproto --in_process
//
// Precedence, last wins: the scenario file; --vessel (the hull: plant,
// nominal model and bounds); --controller_config (fields merged over the
// controller); the named overrides (--controller ... --seed); then the
// defaults of every field still unset (docs/simulator.md).
//
// Exit: 0 ok, 1 the run, a report or the plot failed, 2 bad usage (flags,
// an unreadable or invalid scenario).
#include <unistd.h>

#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <string>
#include <system_error>

#include "absl/flags/flag.h"
#include "absl/strings/str_cat.h"
#include "absl/time/time.h"
#include "common/command_line.h"
#include "common/text_proto.h"

#include "client/client_flags.h"
#include "sim/control_link.h"
#include "sim/runner.h"
#include "sim/scenario.h"
#include "sim/vessel_profile.h"

ABSL_FLAG(std::string, scenario, "", "Scenario file (shipctl.sim.v1.Scenario, protobuf text).");
ABSL_FLAG(std::string, vessel, "",
          "Vessel profile (shipctl.sim.v1.VesselProfile, sim/vessels/*.textproto): its ship and "
          "bounds replace the scenario's controller.ship and controller.bounds, and its plant "
          "and plant_saturation (the plant is the profile's hull, without mismatch). Path, "
          "sample time, weights, disturbances and sensors stay the scenario's. Applied before "
          "--controller_config and the other overrides.");
ABSL_FLAG(std::string, controller_config, "",
          "shipctl.v1.ControllerConfig fields as protobuf text (e.g. 'mpc { q { x: 1e5 y: 1e5 "
          "psi: 100 } }'), merged over the scenario's controller after --vessel and before "
          "--controller, --observer, --solver and the horizons.");
ABSL_FLAG(std::string, server, "", "Drive the controller on this ship_server (HOST:PORT).");
ABSL_FLAG(bool, in_process, false, "Run the controller in this process instead of a server.");
ABSL_FLAG(std::string, controller, "", "Override: ltv | paper | paper_jacobian | los_pid.");
ABSL_FLAG(std::string, observer, "", "Override: direct | ekf.");
ABSL_FLAG(std::string, solver, "", "Override: qp | ga.");
ABSL_FLAG(int, horizon, 0, "Override the horizon N (0: the scenario's).");
ABSL_FLAG(int, control_horizon, 0, "Override the control horizon Nc (0: the scenario's).");
ABSL_FLAG(int64_t, seed, -1, "Override the scenario seed (-1: the scenario's).");
ABSL_FLAG(std::string, report_json, "", "Write the report (JSON) here.");
ABSL_FLAG(std::string, csv, "", "Write the per-sample log (CSV) here.");
ABSL_FLAG(std::string, plot_dir, "", "Write PNG plots here (needs /usr/bin/python3 + matplotlib).");
ABSL_FLAG(std::string, plot_script, "",
          "Plot script (default: sim/plot_run.py of the source tree).");
ABSL_FLAG(double, realtime_factor, 0, "Pace the run at this multiple of real time (0: flat out).");
ABSL_FLAG(double, reconnect_s, 30, "With --server: how long to retry a lost connection.");
ABSL_FLAG(bool, quiet, false, "Do not print the metrics table.");

namespace {

// Bad usage unless told otherwise.
int Fail(const std::string& message, int code = shipctl::kExitUsage) {
  std::fprintf(stderr, "ship_sim: %s\n", message.c_str());
  return code;
}

std::string DefaultPlotScript() {
  const std::string candidates[] = {
#ifdef SHIPCTL_SOURCE_DIR
      std::string(SHIPCTL_SOURCE_DIR) + "/sim/plot_run.py",
#endif
      "/usr/share/shipctl/plot_run.py"};
  for (const std::string& c : candidates) {
    if (access(c.c_str(), R_OK) == 0) return c;
  }
  return "";
}

std::string ShellQuote(const std::string& s) {
  std::string out = "'";
  for (char c : s) out += (c == '\'') ? std::string("'\\''") : std::string(1, c);
  return out + "'";
}

}  // namespace

int main(int argc, char** argv) {
  const shipctl::ParsedCommandLine cl = shipctl::ParseCommandLineOrExit(
      "ship_sim",
      "Runs a scenario in closed loop against a ship_server or in process.\n"
      "  ship_sim --scenario=FILE (--server=HOST:PORT | --in_process) [--vessel=FILE] "
      "[--controller_config=TEXT] [--report_json=F] [--csv=F] [--plot_dir=D]",
      argc, argv);
  if (!cl.positional.empty()) {
    return Fail(absl::StrCat("unexpected argument '", cl.positional[0], "' (see --help)"));
  }
  using shipctl::sim::v1::Scenario;

  const std::string file = absl::GetFlag(FLAGS_scenario);
  if (file.empty()) return Fail("--scenario=FILE is required");
  const bool in_process = absl::GetFlag(FLAGS_in_process);
  const std::string server = absl::GetFlag(FLAGS_server);
  if (in_process == !server.empty())
    return Fail("give exactly one of --server=HOST:PORT or --in_process");

  absl::StatusOr<Scenario> loaded = shipctl::sim::LoadScenarioFile(file);
  if (!loaded.ok()) return Fail(std::string(loaded.status().message()));
  Scenario s = *loaded;
  const std::string vessel = absl::GetFlag(FLAGS_vessel);
  if (!vessel.empty()) {
    absl::StatusOr<shipctl::sim::v1::VesselProfile> profile =
        shipctl::sim::LoadVesselProfileFile(vessel);
    if (!profile.ok()) return Fail(std::string(profile.status().message()));
    shipctl::sim::ApplyVesselProfile(*profile, &s);
  }
  auto* c = s.mutable_controller();
  const std::string controller_config = absl::GetFlag(FLAGS_controller_config);
  if (!controller_config.empty()) {
    shipctl::v1::ControllerConfig merged;
    if (absl::Status parsed = shipctl::ParseTextProto(controller_config, &merged); !parsed.ok()) {
      return Fail(absl::StrCat("--controller_config: line ", parsed.message()));
    }
    c->MergeFrom(merged);
  }
  const std::string controller = absl::GetFlag(FLAGS_controller);
  if (controller == "ltv" || controller == "paper" || controller == "paper_jacobian") {
    c->set_kind(shipctl::v1::CONTROLLER_KIND_MPC);
    c->mutable_mpc()->set_linearization(controller == "ltv" ? shipctl::v1::LINEARIZATION_MODE_LTV
                                        : controller == "paper"
                                            ? shipctl::v1::LINEARIZATION_MODE_PAPER
                                            : shipctl::v1::LINEARIZATION_MODE_PAPER_JACOBIAN);
  } else if (controller == "los_pid") {
    c->set_kind(shipctl::v1::CONTROLLER_KIND_LOS_PID);
  } else if (!controller.empty()) {
    return Fail(absl::StrCat("--controller must be ltv, paper, paper_jacobian or los_pid, got '",
                             controller, "'"));
  }
  const std::string observer = absl::GetFlag(FLAGS_observer);
  if (observer == "direct") {
    c->set_observer(shipctl::v1::OBSERVER_KIND_DIRECT);
  } else if (observer == "ekf") {
    c->set_observer(shipctl::v1::OBSERVER_KIND_EKF);
  } else if (!observer.empty()) {
    return Fail(absl::StrCat("--observer must be direct or ekf, got '", observer, "'"));
  }
  const std::string solver = absl::GetFlag(FLAGS_solver);
  if (solver == "qp") {
    c->mutable_mpc()->set_solver(shipctl::v1::SOLVER_KIND_QP);
  } else if (solver == "ga") {
    c->mutable_mpc()->set_solver(shipctl::v1::SOLVER_KIND_GA);
  } else if (!solver.empty()) {
    return Fail(absl::StrCat("--solver must be qp or ga, got '", solver, "'"));
  }
  if (absl::GetFlag(FLAGS_horizon) < 0 || absl::GetFlag(FLAGS_control_horizon) < 0) {
    return Fail("--horizon and --control_horizon must be >= 0");
  }
  if (absl::GetFlag(FLAGS_horizon) > 0) {
    c->mutable_mpc()->set_horizon(absl::GetFlag(FLAGS_horizon));
    if (c->mpc().control_horizon() > c->mpc().horizon()) c->mutable_mpc()->set_control_horizon(0);
  }
  if (absl::GetFlag(FLAGS_control_horizon) > 0) {
    c->mutable_mpc()->set_control_horizon(absl::GetFlag(FLAGS_control_horizon));
  }
  if (absl::GetFlag(FLAGS_seed) >= 0) s.set_seed(static_cast<uint64_t>(absl::GetFlag(FLAGS_seed)));

  absl::StatusOr<Scenario> effective = shipctl::sim::EffectiveScenario(s);
  if (!effective.ok()) return Fail(absl::StrCat(file, ": ", effective.status().message()));

  std::unique_ptr<shipctl::sim::ControlLink> link;
  if (in_process) {
    link = shipctl::sim::MakeInProcessLink();
  } else {
    shipctl::ClientOptions o;
    o.target = server;
    o.reconnect_window = absl::Seconds(absl::GetFlag(FLAGS_reconnect_s));
    shipctl::ApplyClientSecurityFlags(&o);  // --token, --tls_*
    auto remote = shipctl::sim::MakeRemoteLink(o);
    if (!remote.ok()) return Fail(std::string(remote.status().message()));
    link = *std::move(remote);
  }

  shipctl::sim::RunOptions ro;
  ro.csv_path = absl::GetFlag(FLAGS_csv);
  const std::string plot_dir = absl::GetFlag(FLAGS_plot_dir);
  if (!plot_dir.empty()) {
    std::error_code error;
    std::filesystem::create_directories(plot_dir, error);
    if (error)
      return Fail(absl::StrCat("cannot create ", plot_dir, ": ", error.message()),
                  shipctl::kExitFailure);
    if (ro.csv_path.empty()) ro.csv_path = plot_dir + "/run.csv";
  }
  ro.realtime_factor = absl::GetFlag(FLAGS_realtime_factor);
  ro.progress = true;
  absl::StatusOr<shipctl::sim::RunResult> result =
      shipctl::sim::RunClosedLoop(*effective, *link, ro);
  if (!result.ok()) {
    return Fail(absl::StrCat(absl::StatusCodeToString(result.status().code()), ": ",
                             result.status().message()),
                shipctl::kExitFailure);
  }
  if (!absl::GetFlag(FLAGS_quiet)) std::printf("%s", shipctl::sim::MetricsTable(*result).c_str());
  const std::string report = absl::GetFlag(FLAGS_report_json);
  if (!report.empty()) {
    std::ofstream out(report);
    out << shipctl::sim::ReportJson(*result);
    if (!out) return Fail(absl::StrCat("cannot write ", report), shipctl::kExitFailure);
  }
  if (!plot_dir.empty()) {
    std::string script = absl::GetFlag(FLAGS_plot_script);
    if (script.empty()) script = DefaultPlotScript();
    if (script.empty())
      return Fail("plot script not found (give --plot_script)", shipctl::kExitFailure);
    const std::string cmd = absl::StrCat(
        "/usr/bin/python3 ", ShellQuote(script), " --csv ", ShellQuote(ro.csv_path), " --out_dir ",
        ShellQuote(plot_dir), " --title ", ShellQuote(effective->name()));
    if (std::system(cmd.c_str()) != 0) return Fail("plotting failed", shipctl::kExitFailure);
  }
  return 0;
}
