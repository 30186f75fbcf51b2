#include "common/channel_credentials.h"

#include <utility>

#include "common/file.h"

namespace shipctl {

absl::StatusOr<std::shared_ptr<grpc::ChannelCredentials>> MakeChannelCredentials(
    const TlsClientFiles& files, grpc::ChannelArguments* args) {
  if (files.cert_file.empty() != files.key_file.empty()) {
    return absl::InvalidArgumentError("tls_cert_file and tls_key_file go together");
  }
  if (files.ca_file.empty() && (!files.cert_file.empty() || !files.server_name.empty())) {
    return absl::InvalidArgumentError(
        "a client certificate or tls_server_name needs tls_ca_file (TLS)");
  }
  if (files.ca_file.empty()) return grpc::InsecureChannelCredentials();

  grpc::SslCredentialsOptions ssl;
  absl::StatusOr<std::string> pem = ReadFile(files.ca_file);
  if (!pem.ok()) return pem.status();
  ssl.pem_root_certs = *std::move(pem);
  if (!files.cert_file.empty()) {
    absl::StatusOr<std::string> cert = ReadFile(files.cert_file);
    if (!cert.ok()) return cert.status();
    absl::StatusOr<std::string> key = ReadFile(files.key_file);
    if (!key.ok()) return key.status();
    ssl.pem_cert_chain = *std::move(cert);
    ssl.pem_private_key = *std::move(key);
  }
  if (!files.server_name.empty()) args->SetSslTargetNameOverride(files.server_name);
  return grpc::SslCredentials(ssl);
}

}  // namespace shipctl
