// ship_health_probe: asks a server's grpc.health.v1.Health/Check and exits 0
// only when it answers SERVING. For Docker HEALTHCHECK and Kubernetes exec
// probes.
//
//   ship_health_probe --addr=127.0.0.1:50051 [--service=shipctl.v1.ShipControl]
//   ship_health_probe --addr=ship:50051 --tls_ca=ca.pem [--tls_cert=c.pem --tls_key=c.key]
//
// With --tls_ca the probe speaks TLS (and, with a client certificate, mTLS),
// so a TLS-only server stays probe-able. Health needs no bearer token.
//
// Prints the status (SERVING, NOT_SERVING, ...) or the RPC error on stdout.
// Exit: 0 SERVING, 1 any other status, 2 the call failed (unreachable,
// deadline, unknown service), 64 bad usage.
#include <cstdio>
#include <fstream>
#include <memory>
#include <sstream>
#include <string>

#include "absl/flags/flag.h"
#include "absl/flags/parse.h"
#include "absl/flags/usage.h"
#include "absl/time/clock.h"
#include "absl/time/time.h"
#include "grpc/health/v1/health.grpc.pb.h"
#include <grpcpp/grpcpp.h>

ABSL_FLAG(std::string, addr, "127.0.0.1:50051", "Server address HOST:PORT");
ABSL_FLAG(std::string, service, "", "Service to ask about; empty: the server as a whole");
ABSL_FLAG(double, timeout_s, 2, "Deadline for the check, seconds");
ABSL_FLAG(std::string, tls_ca, "", "PEM root certificates: speak TLS (empty: plaintext)");
ABSL_FLAG(std::string, tls_cert, "", "PEM client certificate for mTLS (needs --tls_ca)");
ABSL_FLAG(std::string, tls_key, "", "PEM client private key for mTLS (with --tls_cert)");
ABSL_FLAG(std::string, tls_server_name, "",
          "Expected server certificate name, when it differs from --addr's host");

namespace {

// The whole file, or false when it cannot be read.
bool ReadFile(const std::string& path, std::string* out) {
  std::ifstream in(path, std::ios::binary);
  if (!in) return false;
  std::ostringstream buffer;
  buffer << in.rdbuf();
  *out = buffer.str();
  return static_cast<bool>(in) || in.eof();
}

}  // namespace

int main(int argc, char** argv) {
  absl::SetProgramUsageMessage(
      "Checks grpc.health.v1 on a server; exit 0 only when SERVING.\n"
      "  ship_health_probe --addr=HOST:PORT [--service=NAME] [--timeout_s=2]\n"
      "      [--tls_ca=PEM [--tls_cert=PEM --tls_key=PEM] [--tls_server_name=NAME]]");
  absl::ParseCommandLine(argc, argv);
  const std::string addr = absl::GetFlag(FLAGS_addr);
  const double timeout_s = absl::GetFlag(FLAGS_timeout_s);
  if (addr.empty() || !(timeout_s > 0)) {
    std::fprintf(stderr, "ship_health_probe: need --addr and --timeout_s > 0\n");
    return 64;
  }

  const std::string ca = absl::GetFlag(FLAGS_tls_ca), cert = absl::GetFlag(FLAGS_tls_cert),
                    key = absl::GetFlag(FLAGS_tls_key),
                    server_name = absl::GetFlag(FLAGS_tls_server_name);
  if (ca.empty() && (!cert.empty() || !key.empty() || !server_name.empty())) {
    std::fprintf(stderr,
                 "ship_health_probe: --tls_cert/--tls_key/--tls_server_name need --tls_ca\n");
    return 64;
  }
  if (cert.empty() != key.empty()) {
    std::fprintf(stderr, "ship_health_probe: --tls_cert and --tls_key go together\n");
    return 64;
  }
  std::shared_ptr<grpc::ChannelCredentials> credentials = grpc::InsecureChannelCredentials();
  grpc::ChannelArguments args;
  if (!ca.empty()) {
    grpc::SslCredentialsOptions ssl;
    const std::pair<const std::string*, std::string*> files[] = {
        {&ca, &ssl.pem_root_certs}, {&cert, &ssl.pem_cert_chain}, {&key, &ssl.pem_private_key}};
    for (const auto& [path, contents] : files) {
      if (!path->empty() && !ReadFile(*path, contents)) {
        std::fprintf(stderr, "ship_health_probe: cannot read %s\n", path->c_str());
        return 64;
      }
    }
    credentials = grpc::SslCredentials(ssl);
    if (!server_name.empty()) args.SetSslTargetNameOverride(server_name);
  }
  auto channel = grpc::CreateCustomChannel(addr, credentials, args);
  auto stub = grpc::health::v1::Health::NewStub(channel);
  grpc::ClientContext context;
  context.set_deadline(absl::ToChronoTime(absl::Now() + absl::Seconds(timeout_s)));
  // Wait for the connection within the deadline rather than failing at once
  // while a just-started server is still coming up.
  context.set_wait_for_ready(true);
  grpc::health::v1::HealthCheckRequest request;
  request.set_service(absl::GetFlag(FLAGS_service));
  grpc::health::v1::HealthCheckResponse response;
  const grpc::Status status = stub->Check(&context, request, &response);
  if (!status.ok()) {
    std::printf("ERROR %d %s\n", static_cast<int>(status.error_code()),
                status.error_message().c_str());
    return 2;
  }
  std::printf("%s\n",
              grpc::health::v1::HealthCheckResponse::ServingStatus_Name(response.status()).c_str());
  return response.status() == grpc::health::v1::HealthCheckResponse::SERVING ? 0 : 1;
}
