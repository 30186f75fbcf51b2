// gRPC channel credentials of a shipctl client: plaintext, TLS, or mTLS from
// PEM files (the --tls_ca / --tls_cert / --tls_key / --tls_server_name flags
// of client/client_flags.h).
#ifndef SHIPCTL_COMMON_CHANNEL_CREDENTIALS_H_
#define SHIPCTL_COMMON_CHANNEL_CREDENTIALS_H_

#include <memory>
#include <string>

#include "absl/status/statusor.h"
#include <grpcpp/security/credentials.h>
#include <grpcpp/support/channel_arguments.h>

namespace shipctl {

struct TlsClientFiles {
  // PEM root certificates; empty: plaintext (then the rest must be empty).
  std::string ca_file;
  // mTLS: certificate chain and private key, both or neither.
  std::string cert_file;
  std::string key_file;
  // Name expected in the server's certificate instead of the target's host.
  std::string server_name;
};

// Insecure credentials without ca_file, else SSL credentials from the files;
// a server_name goes into `args` as the SSL target name override.
// InvalidArgument for an inconsistent set (cert without key, cert or
// server_name without ca), NotFound ("cannot read 'PATH'") for an unreadable
// file.
absl::StatusOr<std::shared_ptr<grpc::ChannelCredentials>> MakeChannelCredentials(
    const TlsClientFiles& files, grpc::ChannelArguments* args);

}  // namespace shipctl

#endif  // SHIPCTL_COMMON_CHANNEL_CREDENTIALS_H_
