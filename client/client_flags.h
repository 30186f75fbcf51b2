// The command-line flags shared by the shipctl binaries that talk to
// ship_server through ShipControlClient (ship_client, ship_sim --server,
// ship_load, ship_health_probe): how to authenticate and whether to speak TLS.
//
//   --token=T            bearer token, sent as 'authorization: Bearer T'
//   --tls_ca=PEM         root certificates: TLS instead of plaintext
//   --tls_cert=PEM       mTLS client certificate chain (with --tls_key)
//   --tls_key=PEM        mTLS private key of --tls_cert
//   --tls_server_name=N  name expected in the server's certificate
//                        (default: the host of the target)
//
// Defined once here; a binary that links this file has them. Validation
// (cert and key together, files readable) is ShipControlClient::Connect's.
#ifndef SHIPCTL_CLIENT_CLIENT_FLAGS_H_
#define SHIPCTL_CLIENT_CLIENT_FLAGS_H_

#include <string>
#include <vector>

#include "common/channel_credentials.h"

#include "client/ship_control_client.h"

namespace shipctl {

// Copies the flags above into options (token, tls_*); other fields unchanged.
void ApplyClientSecurityFlags(ClientOptions* options);

// The --tls_* flags, for a binary that builds its own channel
// (ship_health_probe).
TlsClientFiles TlsFilesFromFlags();

// The flags' names, for binaries that check their command line against a list.
const std::vector<std::string>& ClientSecurityFlagNames();

}  // namespace shipctl

#endif  // SHIPCTL_CLIENT_CLIENT_FLAGS_H_
