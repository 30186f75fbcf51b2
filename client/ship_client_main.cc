// ship_client: operator CLI for a ship_server (grpcurl is not in Debian).
//
//   ship_client [--server=HOST:PORT] [--token=T] [--tls_ca=PEM] <command> [flags]
//     mTLS: --tls_cert=PEM --tls_key=PEM; --tls_server_name=NAME overrides the
//     name expected in the server's certificate.
//
// Commands:
//   health [--service=NAME]        prints SERVING / NOT_SERVING / ...; exit 0 iff SERVING
//   create --scenario=FILE         creates a session from a shipctl.sim.v1.Scenario textproto
//                                  (controller, path, initial_pose); prints the
//                                  CreateSessionResponse (id + effective config) as text proto
//   list                           prints the ListSessionsResponse
//   get --session=ID               prints the SessionInfo
//   step --session=ID --seq=N --t=T (--x= --y= --psi= | --missing) [--prediction]
//                                  one unary Step; prints the StepReply
//   update --session=ID --update=FILE
//                                  applies an UpdateSessionRequest textproto
//   close --session=ID
//   export --session=ID --out=FILE [--close_after_export]
//                                  writes the session's SessionSnapshot (binary, the
//                                  format of a --state_dir file) to FILE
//   import --in=FILE               installs a snapshot (binary or text format) under its
//                                  id; prints the SessionInfo
//
// Exit codes: 0 success, 1 RPC error ("ERROR <CODE>: message" on stderr) or
// health not SERVING, 2 bad command line (unknown flag or command, missing
// required flag, bad value) or unreadable input file (one line on stderr).
// --version prints the version, --help the usage.
#include <fstream>
#include <iostream>
#include <set>
#include <string>
#include <vector>

#include "absl/flags/flag.h"
#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/strings/match.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_join.h"
#include "absl/strings/string_view.h"
#include "absl/time/time.h"
#include "common/command_line.h"
#include "common/file.h"
#include "common/text_proto.h"
#include "google/protobuf/message.h"

#include "client/client_flags.h"
#include "client/ship_control_client.h"
#include "shipctl/sim/v1/scenario.pb.h"

ABSL_FLAG(std::string, server, "127.0.0.1:50051", "ship_server address, HOST:PORT");
ABSL_FLAG(double, timeout_s, 5.0, "deadline of each call, s");
ABSL_FLAG(std::string, service, "", "health: service name ('' = the whole server)");
ABSL_FLAG(std::string, scenario, "", "create: shipctl.sim.v1.Scenario textproto file");
ABSL_FLAG(std::string, label, "", "create: session label (default: the scenario name)");
ABSL_FLAG(double, start_time_s, 0.0, "create: time of the first step, s");
ABSL_FLAG(std::string, session, "", "get/step/update/close: session id");
ABSL_FLAG(uint64_t, seq, 0, "step: sequence number");
ABSL_FLAG(double, t, 0.0, "step: sample time, s");
ABSL_FLAG(double, x, 0.0, "step: measured north position, m");
ABSL_FLAG(double, y, 0.0, "step: measured east position, m");
ABSL_FLAG(double, psi, 0.0, "step: measured heading, rad");
ABSL_FLAG(bool, missing, false, "step: the pose sample is missing");
ABSL_FLAG(bool, prediction, false, "step: ask for the predicted outputs");
ABSL_FLAG(std::string, update, "", "update: shipctl.v1.UpdateSessionRequest textproto file");
ABSL_FLAG(std::string, out, "", "export: write the SessionSnapshot (binary) here");
ABSL_FLAG(bool, close_after_export, false, "export: close the session once exported");
ABSL_FLAG(std::string, in, "", "import: SessionSnapshot file (binary or text format)");

namespace {

constexpr int kExitRpcError = shipctl::kExitFailure;
constexpr int kExitUsage = shipctl::kExitUsage;

constexpr char kUsage[] =
    "usage: ship_client [--server=HOST:PORT] [--token=T] [--tls_ca=PEM] [--timeout_s=S] "
    "<command> [flags]\n"
    "  mTLS: [--tls_cert=PEM --tls_key=PEM] [--tls_server_name=NAME]\n"
    "commands:\n"
    "  health [--service=NAME]\n"
    "  create --scenario=FILE [--label=L] [--start_time_s=T]\n"
    "  list\n"
    "  get --session=ID\n"
    "  step --session=ID --seq=N --t=T (--x=X --y=Y --psi=PSI | --missing) [--prediction]\n"
    "  update --session=ID --update=FILE\n"
    "  close --session=ID\n"
    "  export --session=ID --out=FILE [--close_after_export]\n"
    "  import --in=FILE\n"
    "exit codes: 0 ok, 1 RPC error (or health not SERVING), 2 bad usage or unreadable input "
    "file";

absl::Status Require(const shipctl::ParsedCommandLine& cl, const std::string& command,
                     const std::vector<std::string>& flags) {
  std::vector<std::string> missing;
  for (const std::string& f : flags) {
    if (!cl.given.count(f)) missing.push_back("--" + f);
  }
  if (missing.empty()) return absl::OkStatus();
  return absl::InvalidArgumentError(absl::StrCat(command, " needs ", absl::StrJoin(missing, ", ")));
}

void PrintMessage(const google::protobuf::Message& message) {
  std::cout << shipctl::ToTextProto(message) << std::flush;
}

int RpcError(const absl::Status& status) {
  std::cerr << "ERROR " << absl::StatusCodeToString(status.code()) << ": " << status.message()
            << "\n";
  return kExitRpcError;
}

int UsageError(absl::string_view message) { return shipctl::UsageError("ship_client", message); }

int Run(int argc, char** argv) {
  const shipctl::ParsedCommandLine cl =
      shipctl::ParseCommandLineOrExit("ship_client", kUsage, argc, argv);
  if (cl.positional.size() != 1) {
    return UsageError(cl.positional.empty() ? "no command given"
                                            : absl::StrCat("expected one command, got ",
                                                           absl::StrJoin(cl.positional, " ")));
  }
  const std::string& command = cl.positional[0];
  static const std::set<std::string> kCommands = {"health", "create", "list",   "get",   "step",
                                                  "update", "close",  "export", "import"};
  if (!kCommands.count(command)) return UsageError(absl::StrCat("unknown command '", command, "'"));

  // Per-command required flags, and inputs read before any RPC.
  absl::Status required = absl::OkStatus();
  if (command == "create") required = Require(cl, command, {"scenario"});
  if (command == "get" || command == "close") required = Require(cl, command, {"session"});
  if (command == "update") required = Require(cl, command, {"session", "update"});
  if (command == "export") required = Require(cl, command, {"session", "out"});
  if (command == "import") required = Require(cl, command, {"in"});
  if (command == "step") {
    required = Require(cl, command, {"session", "seq", "t"});
    if (required.ok() && !absl::GetFlag(FLAGS_missing)) {
      required = Require(cl, "step without --missing", {"x", "y", "psi"});
    }
  }
  if (!required.ok()) return UsageError(required.message());
  const double timeout_s = absl::GetFlag(FLAGS_timeout_s);
  if (!(timeout_s > 0)) return UsageError("--timeout_s must be > 0");

  shipctl::sim::v1::Scenario scenario;
  if (command == "create") {
    absl::Status read = shipctl::ReadTextProtoFile(absl::GetFlag(FLAGS_scenario), &scenario);
    if (!read.ok()) return UsageError(read.message());
  }
  shipctl::v1::UpdateSessionRequest update;
  if (command == "update") {
    absl::Status read = shipctl::ReadTextProtoFile(absl::GetFlag(FLAGS_update), &update);
    if (!read.ok()) return UsageError(read.message());
    update.set_session_id(absl::GetFlag(FLAGS_session));
  }
  shipctl::v1::SessionSnapshot snapshot;
  if (command == "import") {
    const std::string in = absl::GetFlag(FLAGS_in);
    absl::StatusOr<std::string> bytes = shipctl::ReadFile(in);
    if (!bytes.ok()) return UsageError(bytes.status().message());
    // Binary as written by export or a --state_dir; text for a hand edit.
    if (!snapshot.ParseFromString(*bytes)) {
      absl::Status read = shipctl::ReadTextProtoFile(in, &snapshot);
      if (!read.ok()) return UsageError(read.message());
    }
  }

  shipctl::ClientOptions options;
  options.target = absl::GetFlag(FLAGS_server);
  shipctl::ApplyClientSecurityFlags(&options);
  options.call_timeout = absl::Seconds(timeout_s);
  absl::StatusOr<std::unique_ptr<shipctl::ShipControlClient>> client =
      shipctl::ShipControlClient::Connect(options);
  if (!client.ok()) return UsageError(client.status().message());
  shipctl::ShipControlClient& c = **client;

  if (command == "health") {
    absl::StatusOr<std::string> health = c.HealthCheck(absl::GetFlag(FLAGS_service));
    if (!health.ok()) return RpcError(health.status());
    std::cout << *health << "\n";
    return *health == "SERVING" ? 0 : kExitRpcError;
  }
  if (command == "create") {
    shipctl::v1::CreateSessionRequest request;
    *request.mutable_config() = scenario.controller();
    *request.mutable_path() = scenario.path();
    *request.mutable_initial_pose() = scenario.initial_pose();
    request.set_start_time_s(absl::GetFlag(FLAGS_start_time_s));
    request.set_label(cl.given.count("label") ? absl::GetFlag(FLAGS_label) : scenario.name());
    absl::StatusOr<shipctl::v1::CreateSessionResponse> response = c.CreateSession(request);
    if (!response.ok()) return RpcError(response.status());
    PrintMessage(*response);
    return 0;
  }
  if (command == "list") {
    absl::StatusOr<shipctl::v1::ListSessionsResponse> response = c.ListSessions();
    if (!response.ok()) return RpcError(response.status());
    PrintMessage(*response);
    return 0;
  }
  if (command == "get") {
    absl::StatusOr<shipctl::v1::SessionInfo> info = c.GetSession(absl::GetFlag(FLAGS_session));
    if (!info.ok()) return RpcError(info.status());
    PrintMessage(*info);
    return 0;
  }
  if (command == "step") {
    shipctl::v1::StepRequest request;
    request.set_session_id(absl::GetFlag(FLAGS_session));
    request.set_seq(absl::GetFlag(FLAGS_seq));
    request.set_t_s(absl::GetFlag(FLAGS_t));
    request.set_pose_missing(absl::GetFlag(FLAGS_missing));
    if (!request.pose_missing()) {
      request.mutable_pose()->set_x_m(absl::GetFlag(FLAGS_x));
      request.mutable_pose()->set_y_m(absl::GetFlag(FLAGS_y));
      request.mutable_pose()->set_psi_rad(absl::GetFlag(FLAGS_psi));
    }
    request.set_want_prediction(absl::GetFlag(FLAGS_prediction));
    absl::StatusOr<shipctl::v1::StepReply> reply = c.Step(request);
    if (!reply.ok()) return RpcError(reply.status());
    PrintMessage(*reply);
    return 0;
  }
  if (command == "update") {
    absl::StatusOr<shipctl::v1::SessionInfo> info = c.UpdateSession(update);
    if (!info.ok()) return RpcError(info.status());
    PrintMessage(*info);
    return 0;
  }
  if (command == "export") {
    absl::StatusOr<shipctl::v1::SessionSnapshot> exported =
        c.ExportSession(absl::GetFlag(FLAGS_session), absl::GetFlag(FLAGS_close_after_export));
    if (!exported.ok()) return RpcError(exported.status());
    const std::string out = absl::GetFlag(FLAGS_out);
    std::ofstream file(out, std::ios::binary | std::ios::trunc);
    file << exported->SerializeAsString();
    file.close();
    if (!file) {
      std::cerr << "ship_client: cannot write '" << out << "'\n";
      return kExitUsage;
    }
    std::cout << "exported " << exported->session_id() << " (seq " << exported->last_seq()
              << ") to " << out << "\n";
    return 0;
  }
  if (command == "import") {
    absl::StatusOr<shipctl::v1::SessionInfo> info = c.ImportSession(snapshot);
    if (!info.ok()) return RpcError(info.status());
    PrintMessage(*info);
    return 0;
  }
  // close
  const std::string session = absl::GetFlag(FLAGS_session);
  absl::Status closed = c.CloseSession(session);
  if (!closed.ok()) return RpcError(closed);
  std::cout << "closed " << session << "\n";
  return 0;
}

}  // namespace

int main(int argc, char** argv) { return Run(argc, argv); }
