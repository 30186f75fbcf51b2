#include "client/client_flags.h"

#include "absl/flags/flag.h"

ABSL_FLAG(std::string, token, "", "Bearer token, sent as 'authorization' metadata");
ABSL_FLAG(std::string, tls_ca, "", "PEM root certificates: use TLS instead of plaintext");
ABSL_FLAG(std::string, tls_cert, "", "mTLS: PEM client certificate chain (with --tls_key)");
ABSL_FLAG(std::string, tls_key, "", "mTLS: PEM private key of --tls_cert");
ABSL_FLAG(std::string, tls_server_name, "",
          "Name expected in the server's certificate (default: the host of the server address)");

namespace shipctl {

void ApplyClientSecurityFlags(ClientOptions* options) {
  options->token = absl::GetFlag(FLAGS_token);
  options->tls_ca_file = absl::GetFlag(FLAGS_tls_ca);
  options->tls_cert_file = absl::GetFlag(FLAGS_tls_cert);
  options->tls_key_file = absl::GetFlag(FLAGS_tls_key);
  options->tls_server_name = absl::GetFlag(FLAGS_tls_server_name);
}

TlsClientFiles TlsFilesFromFlags() {
  return {.ca_file = absl::GetFlag(FLAGS_tls_ca),
          .cert_file = absl::GetFlag(FLAGS_tls_cert),
          .key_file = absl::GetFlag(FLAGS_tls_key),
          .server_name = absl::GetFlag(FLAGS_tls_server_name)};
}

const std::vector<std::string>& ClientSecurityFlagNames() {
  static const auto* names =
      new std::vector<std::string>{"token", "tls_ca", "tls_cert", "tls_key", "tls_server_name"};
  return *names;
}

}  // namespace shipctl
