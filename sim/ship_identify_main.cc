// ship_identify: identifies the 3-DOF ship model from a logged run
// (control/system_identification.h) and writes it as a vessel file.
//
//   ship_sim --scenario=sim/scenarios/zigzag.textproto --in_process --csv=out/zigzag.csv
//   ship_identify --log=out/zigzag.csv --out=out/vessel.textproto [--model=diagonal|full]
//                 [--vessel=sim/vessels/paper.textproto]
//
// The log: CSV with a header row and the columns t_s, x_m, y_m, psi_rad
// (measured pose; all three empty: missing), surge_n, yaw_nm (applied input),
// in any order, others ignored (sim/identification_log.h). The output is the
// shipctl.v1.ShipParameters message (ControllerConfig.ship of CreateSession),
// or with --vessel=FILE that vessel profile (shipctl.sim.v1.VesselProfile)
// with its ship replaced by the identified one.
//
// Exit: 0 ok, 1 the log does not identify a model (too short, not excited,
// not finite, a non-physical fit) or the output cannot be written, 2 bad
// usage (flags, an unreadable or malformed log or vessel file).
#include <cstdio>
#include <fstream>
#include <string>

#include "absl/flags/flag.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "common/command_line.h"
#include "common/file.h"
#include "common/text_proto.h"

#include "config/config_convert.h"
#include "control/system_identification.h"
#include "shipctl/sim/v1/vessel.pb.h"
#include "sim/identification_log.h"

ABSL_FLAG(std::string, log, "", "The log (CSV: t_s,x_m,y_m,psi_rad,surge_n,yaw_nm).");
ABSL_FLAG(std::string, out, "", "Write the identified model here (protobuf text).");
ABSL_FLAG(std::string, model, "diagonal",
          "diagonal (m11 m22 m33 d11 d22 d33) | full (also m23 d23 d32 and quadratic damping).");
ABSL_FLAG(std::string, vessel, "",
          "Write this vessel profile with the identified ship instead of ShipParameters alone.");
ABSL_FLAG(double, validation_fraction, 0.25, "The end of the log held out for validation.");
ABSL_FLAG(double, segment_s, 40, "Output-error segment length, s.");

namespace {

int Fail(const std::string& message, int code = shipctl::kExitUsage) {
  std::fprintf(stderr, "ship_identify: %s\n", message.c_str());
  return code;
}

}  // namespace

int main(int argc, char** argv) {
  const shipctl::ParsedCommandLine cl = shipctl::ParseCommandLineOrExit(
      "ship_identify",
      "Identifies the ship model from a logged run and writes it as a vessel file.\n"
      "  ship_identify --log=FILE.csv --out=vessel.textproto [--model=diagonal|full] "
      "[--vessel=PROFILE]",
      argc, argv);
  if (!cl.positional.empty()) {
    return Fail(absl::StrCat("unexpected argument '", cl.positional[0], "' (see --help)"));
  }
  const std::string log_path = absl::GetFlag(FLAGS_log);
  const std::string out_path = absl::GetFlag(FLAGS_out);
  if (log_path.empty()) return Fail("--log=FILE is required");
  if (out_path.empty()) return Fail("--out=FILE is required");
  shipctl::control::IdentificationOptions options;
  const std::string model = absl::GetFlag(FLAGS_model);
  if (model == "full") {
    options.model = shipctl::control::IdentifiedModel::kFull;
  } else if (model != "diagonal") {
    return Fail(absl::StrCat("--model must be diagonal or full, got '", model, "'"));
  }
  options.validation_fraction = absl::GetFlag(FLAGS_validation_fraction);
  options.segment_s = absl::GetFlag(FLAGS_segment_s);
  if (absl::Status s = shipctl::control::CheckIdentificationOptions(options); !s.ok()) {
    return Fail(absl::StrCat("bad option: ", s.message()));  // a usage error: exit 2
  }

  shipctl::sim::v1::VesselProfile vessel;
  const std::string vessel_path = absl::GetFlag(FLAGS_vessel);
  if (!vessel_path.empty()) {
    if (absl::Status s = shipctl::ReadTextProtoFile(vessel_path, &vessel); !s.ok()) {
      return Fail(absl::StrCat(vessel_path, ": ", s.message()));
    }
  }
  absl::StatusOr<std::string> text = shipctl::ReadFile(log_path);
  if (!text.ok()) return Fail(std::string(text.status().message()));
  auto samples = shipctl::sim::ParseIdentificationCsv(*text);
  if (!samples.ok()) return Fail(absl::StrCat(log_path, ": ", samples.status().message()));

  absl::StatusOr<shipctl::control::IdentificationResult> r =
      shipctl::control::IdentifyShip(*samples, options);
  if (!r.ok()) {
    return Fail(absl::StrCat(log_path, ": ", absl::StatusCodeToString(r.status().code()), ": ",
                             r.status().message()),
                shipctl::kExitFailure);
  }
  const int count = options.model == shipctl::control::IdentifiedModel::kFull
                        ? shipctl::control::kIdentifiedParameterCount
                        : 6;
  std::printf("%s: %zu samples, model %s, estimation t < %.1f s, %d iterations\n", log_path.c_str(),
              samples->size(), model.c_str(), r->estimation_end_s, r->iterations);
  std::printf("%-9s %14s %12s %9s\n", "parameter", "value", "std. error", "relative");
  for (int i = 0; i < count; ++i) {
    const double v = shipctl::control::IdentifiedParameter(r->params, i);
    const double se = shipctl::control::IdentifiedParameter(r->standard_error, i);
    std::printf("%-9s %14.6g %12.3g %8.2f%%\n", shipctl::control::IdentifiedParameterName(i), v, se,
                v != 0 ? 100 * se / std::abs(v) : 0.0);
  }
  std::printf("pose noise (from the fit): %.4f m, %.4f deg\n", r->position_noise_m,
              r->heading_noise_rad * 180 / 3.141592653589793);
  std::printf("fit:        position RMS %.4f m, heading RMS %.4f deg\n", r->fit_position_rms_m,
              r->fit_heading_rms_rad * 180 / 3.141592653589793);
  std::printf("residual autocorrelation (RMS over lags 1-10, beyond chance; white ~0): %.3f\n",
              r->residual_whiteness);
  std::printf("validation: position RMS %.4f m, heading RMS %.4f deg (held-out t >= %.1f s)\n",
              r->validation_position_rms_m, r->validation_heading_rms_rad * 180 / 3.141592653589793,
              r->estimation_end_s);

  const shipctl::v1::ShipParameters ship = shipctl::FromShipParams(r->params);
  std::string out_text;
  if (vessel_path.empty()) {
    out_text = absl::StrCat("# shipctl.v1.ShipParameters identified by ship_identify from ",
                            log_path, " (model ", model, ")\n", shipctl::ToTextProto(ship));
  } else {
    *vessel.mutable_ship() = ship;
    vessel.set_description(
        absl::StrCat(vessel.description(), " (ship identified from ", log_path, ")"));
    out_text =
        absl::StrCat("# shipctl.sim.v1.VesselProfile, ship identified by ship_identify from ",
                     log_path, " (model ", model, ")\n", shipctl::ToTextProto(vessel));
  }
  std::ofstream out(out_path);
  out << out_text;
  out.close();
  if (!out) return Fail(absl::StrCat("cannot write ", out_path), shipctl::kExitFailure);
  std::printf("wrote %s\n", out_path.c_str());
  return 0;
}
