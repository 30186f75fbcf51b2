// ship_health_probe: asks a server's grpc.health.v1.Health/Check and exits 0
// only when it answers SERVING. For Docker HEALTHCHECK and Kubernetes exec
// probes.
//
//   ship_health_probe --server=127.0.0.1:50051                 readiness ("send me calls")
//   ship_health_probe --server=127.0.0.1:50051 --service=shipctl.liveness   liveness
//   ship_health_probe --server=ship:50051 --tls_ca=ca.pem [--tls_cert=c.pem --tls_key=c.key]
//
// ship_server's services (ShipServer::kLivenessService, deploy/README.md
// "Health"): "" and shipctl.v1.ShipControl are readiness (NOT_SERVING while
// draining or while its session store is unreachable), shipctl.liveness is
// liveness (SERVING through drains and store outages).
//
// With --tls_ca the probe speaks TLS (and, with a client certificate, mTLS),
// so a TLS-only server stays probe-able. Health needs no bearer token
// (--token is accepted, like every client's, and sent).
// --addr is the deprecated name of --server.
//
// Prints the status (SERVING, NOT_SERVING, ...) or the RPC error on stdout.
// Exit: 0 SERVING, 1 any other status or the call failed (unreachable,
// deadline, unknown service), 2 bad usage.
#include <cstdio>
#include <memory>
#include <string>

#include "absl/flags/flag.h"
#include "absl/strings/str_cat.h"
#include "absl/time/clock.h"
#include "absl/time/time.h"
#include "common/channel_credentials.h"
#include "common/command_line.h"
#include "common/health_check.h"
#include <grpcpp/grpcpp.h>

#include "client/client_flags.h"

ABSL_FLAG(std::string, server, "127.0.0.1:50051", "Server address HOST:PORT");
ABSL_FLAG(std::string, addr, "", "Deprecated name of --server (overrides it when given)");
ABSL_FLAG(std::string, service, "",
          "Health service to ask about; empty: the server as a whole (ship_server: readiness); "
          "shipctl.liveness: ship_server's liveness");
ABSL_FLAG(double, timeout_s, 2, "Deadline for the check, seconds");

namespace {

constexpr char kBinary[] = "ship_health_probe";

}  // namespace

int main(int argc, char** argv) {
  const shipctl::ParsedCommandLine cl = shipctl::ParseCommandLineOrExit(
      kBinary,
      "Checks grpc.health.v1 on a server; exit 0 only when SERVING.\n"
      "  ship_health_probe --server=HOST:PORT [--service=NAME] [--timeout_s=2]\n"
      "      [--tls_ca=PEM [--tls_cert=PEM --tls_key=PEM] [--tls_server_name=NAME]]\n"
      "prints SERVING, NOT_SERVING, ... or ERROR <code> <message>;\n"
      "exit 0 SERVING, 1 any other status or the call failed, 2 bad usage",
      argc, argv);
  if (!cl.positional.empty()) {
    return shipctl::UsageError(kBinary,
                               absl::StrCat("unexpected argument '", cl.positional[0], "'"));
  }
  const std::string server =
      cl.given.count("addr") ? absl::GetFlag(FLAGS_addr) : absl::GetFlag(FLAGS_server);
  const double timeout_s = absl::GetFlag(FLAGS_timeout_s);
  if (server.empty()) return shipctl::UsageError(kBinary, "--server is empty");
  if (!(timeout_s > 0)) return shipctl::UsageError(kBinary, "--timeout_s must be > 0");

  grpc::ChannelArguments args;
  absl::StatusOr<std::shared_ptr<grpc::ChannelCredentials>> credentials =
      shipctl::MakeChannelCredentials(shipctl::TlsFilesFromFlags(), &args);
  if (!credentials.ok()) return shipctl::UsageError(kBinary, credentials.status().message());
  auto channel = grpc::CreateCustomChannel(server, *credentials, args);
  grpc::ClientContext context;
  context.set_deadline(absl::ToChronoTime(absl::Now() + absl::Seconds(timeout_s)));
  // Wait for the connection within the deadline rather than failing at once
  // while a just-started server is still coming up.
  context.set_wait_for_ready(true);
  const absl::StatusOr<std::string> serving =
      shipctl::CheckHealth(channel, absl::GetFlag(FLAGS_service), &context);
  if (!serving.ok()) {
    std::printf("ERROR %d %s\n", static_cast<int>(serving.status().code()),
                std::string(serving.status().message()).c_str());
    return shipctl::kExitFailure;
  }
  std::printf("%s\n", serving->c_str());
  return *serving == "SERVING" ? shipctl::kExitOk : shipctl::kExitFailure;
}
