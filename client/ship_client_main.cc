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
// Exit codes: 0 success, 1 RPC error ("ERROR <CODE>: message" on stderr),
// 2 bad command line or unreadable input file (one line on stderr).
#include <algorithm>
#include <cstdio>
#include <fstream>
#include <iostream>
#include <set>
#include <sstream>
#include <string>
#include <vector>

#include "absl/flags/flag.h"
#include "absl/flags/reflection.h"
#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/strings/match.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_join.h"
#include "absl/strings/string_view.h"
#include "absl/time/time.h"
#include "google/protobuf/io/tokenizer.h"
#include "google/protobuf/message.h"
#include "google/protobuf/text_format.h"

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

constexpr int kExitRpcError = 1;
constexpr int kExitUsage = 2;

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
    "exit codes: 0 ok, 1 RPC error, 2 bad usage or input file\n";

const std::vector<std::string>& FlagNames() {
  static const auto* names = [] {
    auto* v = new std::vector<std::string>{"server"};
    const std::vector<std::string>& security = shipctl::ClientSecurityFlagNames();
    v->insert(v->end(), security.begin(), security.end());
    for (const char* name :
         {"timeout_s", "service", "scenario", "label", "start_time_s", "session", "seq", "t", "x",
          "y", "psi", "missing", "prediction", "update", "out", "close_after_export", "in"}) {
      v->push_back(name);
    }
    return v;
  }();
  return *names;
}

struct CommandLine {
  std::vector<std::string> positional;
  std::set<std::string> present;  // flags given explicitly
  bool help = false;
};

// Parses --name=value, --name value, --bool and --nobool for our flags only.
// absl::ParseCommandLine would exit(1) on a bad flag; we want exit code 2 and
// one line.
absl::StatusOr<CommandLine> Parse(int argc, char** argv) {
  CommandLine cl;
  const std::vector<std::string>& names = FlagNames();
  auto known = [&](const std::string& n) {
    return std::find(names.begin(), names.end(), n) != names.end();
  };
  for (int i = 1; i < argc; ++i) {
    absl::string_view arg = argv[i];
    if (!absl::StartsWith(arg, "-") || arg == "-") {
      cl.positional.emplace_back(arg);
      continue;
    }
    arg.remove_prefix(absl::StartsWith(arg, "--") ? 2 : 1);
    if (arg == "help" || arg == "h") {
      cl.help = true;
      continue;
    }
    std::string name(arg.substr(0, arg.find('=')));
    const bool has_value = arg.find('=') != absl::string_view::npos;
    std::string value(has_value ? arg.substr(arg.find('=') + 1) : "");
    absl::CommandLineFlag* flag = known(name) ? absl::FindCommandLineFlag(name) : nullptr;
    if (flag == nullptr && absl::StartsWith(name, "no") && known(name.substr(2)) && !has_value) {
      flag = absl::FindCommandLineFlag(name.substr(2));
      if (flag != nullptr && flag->IsOfType<bool>()) {
        name = name.substr(2);
        value = "false";
      } else {
        flag = nullptr;
      }
    } else if (flag != nullptr && !has_value) {
      if (flag->IsOfType<bool>()) {
        value = "true";
      } else if (i + 1 < argc) {
        value = argv[++i];
      } else {
        return absl::InvalidArgumentError(absl::StrCat("flag --", name, " needs a value"));
      }
    }
    if (flag == nullptr) {
      return absl::InvalidArgumentError(absl::StrCat("unknown flag --", name));
    }
    std::string error;
    if (!flag->ParseFrom(value, &error)) {
      return absl::InvalidArgumentError(
          absl::StrCat("bad value '", value, "' for --", name, ": ", error));
    }
    cl.present.insert(name);
  }
  return cl;
}

absl::Status Require(const CommandLine& cl, const std::string& command,
                     const std::vector<std::string>& flags) {
  std::vector<std::string> missing;
  for (const std::string& f : flags) {
    if (!cl.present.count(f)) missing.push_back("--" + f);
  }
  if (missing.empty()) return absl::OkStatus();
  return absl::InvalidArgumentError(absl::StrCat(command, " needs ", absl::StrJoin(missing, ", ")));
}

// Reads a text-format proto; the error names the file and the parse error.
absl::Status ReadTextProto(const std::string& path, google::protobuf::Message* message) {
  std::ifstream in(path);
  if (!in) return absl::NotFoundError(absl::StrCat("cannot read '", path, "'"));
  std::ostringstream text;
  text << in.rdbuf();

  // Collects the parser's errors into one line.
  class Collector : public google::protobuf::io::ErrorCollector {
   public:
    void AddError(int line, int column, const std::string& message) override {
      if (first.empty()) first = absl::StrCat(line + 1, ":", column + 1, ": ", message);
    }
    std::string first;
  } collector;
  google::protobuf::TextFormat::Parser parser;
  parser.RecordErrorsTo(&collector);
  if (!parser.ParseFromString(text.str(), message)) {
    return absl::InvalidArgumentError(absl::StrCat("'", path, "' is not a ", message->GetTypeName(),
                                                   " textproto: ", collector.first));
  }
  return absl::OkStatus();
}

void PrintMessage(const google::protobuf::Message& message) {
  std::string text;
  google::protobuf::TextFormat::PrintToString(message, &text);
  std::cout << text << std::flush;
}

int RpcError(const absl::Status& status) {
  std::cerr << "ERROR " << absl::StatusCodeToString(status.code()) << ": " << status.message()
            << "\n";
  return kExitRpcError;
}

int UsageError(absl::string_view message) {
  std::cerr << "ship_client: " << message << " (see --help)\n";
  return kExitUsage;
}

int Run(int argc, char** argv) {
  absl::StatusOr<CommandLine> parsed = Parse(argc, argv);
  if (!parsed.ok()) return UsageError(parsed.status().message());
  const CommandLine& cl = *parsed;
  if (cl.help) {
    std::cout << kUsage << "flags:\n";
    for (const std::string& name : FlagNames()) {
      const absl::CommandLineFlag* flag = absl::FindCommandLineFlag(name);
      std::cout << "  --" << name << " (default '" << flag->DefaultValue() << "'): " << flag->Help()
                << "\n";
    }
    return 0;
  }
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
    absl::Status read = ReadTextProto(absl::GetFlag(FLAGS_scenario), &scenario);
    if (!read.ok()) return UsageError(read.message());
  }
  shipctl::v1::UpdateSessionRequest update;
  if (command == "update") {
    absl::Status read = ReadTextProto(absl::GetFlag(FLAGS_update), &update);
    if (!read.ok()) return UsageError(read.message());
    update.set_session_id(absl::GetFlag(FLAGS_session));
  }
  shipctl::v1::SessionSnapshot snapshot;
  if (command == "import") {
    const std::string in = absl::GetFlag(FLAGS_in);
    std::ifstream file(in, std::ios::binary);
    if (!file) return UsageError(absl::StrCat("cannot read '", in, "'"));
    std::ostringstream bytes;
    bytes << file.rdbuf();
    // Binary as written by export or a --state_dir; text for a hand edit.
    if (!snapshot.ParseFromString(bytes.str())) {
      absl::Status read = ReadTextProto(in, &snapshot);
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
    request.set_label(cl.present.count("label") ? absl::GetFlag(FLAGS_label) : scenario.name());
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
