// Who is calling ship_server: bearer tokens from a tokens file, the client
// certificate of an mTLS connection, or nobody in particular (anonymous).
// The ShipControl service authenticates each call at its top (health and
// reflection stay open, so probes work without a token), then passes the
// resulting Caller to the SessionManager, which enforces session ownership.
#ifndef SHIPCTL_SERVER_SERVICE_AUTH_H_
#define SHIPCTL_SERVER_SERVICE_AUTH_H_

#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "absl/container/flat_hash_map.h"
#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/strings/string_view.h"
#include <grpcpp/grpcpp.h>

#include "server/service/quota.h"
#include "server/service/session_manager.h"

namespace shipctl {

// True iff a == b. Runs in time that depends on the sizes only, not on where
// the contents differ (no early exit), so a mismatch timing does not reveal
// how much of a guessed token was right.
bool ConstantTimeEquals(absl::string_view a, absl::string_view b);

// The tokens file: one token a line,
//
//   TOKEN PRINCIPAL [admin] [sessions=N] [steps_per_s=R]
//
// separated by spaces or tabs; '#' starts a comment line; blank lines are
// skipped. Tokens are printable ASCII, at least kMinTokenLength characters,
// unique; principals are printable ASCII without spaces, and one principal may
// have several tokens (rotation: add the new one, restart, drop the old one).
// sessions= and steps_per_s= set the principal's quota (quota.h; 0: no cap)
// over the flags' defaults; given on several of its lines they must agree.
class TokenTable {
 public:
  static constexpr size_t kMinTokenLength = 16;
  // Largest quota values the file accepts.
  static constexpr int kMaxQuotaSessions = 1000000;
  static constexpr double kMaxQuotaStepsPerS = 1e9;

  // Parses the file's text. `source` names it in errors, which are
  // INVALID_ARGUMENT "SOURCE:LINE: what is wrong" (the token itself is never
  // quoted). A table without tokens is an error: nobody could call.
  static absl::StatusOr<TokenTable> Parse(absl::string_view text, absl::string_view source);
  // Reads and parses `path`; NOT_FOUND when it cannot be read.
  static absl::StatusOr<TokenTable> Load(const std::string& path);

  // The caller a presented token stands for, or null. Compares against every
  // entry in constant time (ConstantTimeEquals, no early exit), so the time
  // taken does not depend on which entry, if any, matched.
  const Caller* Lookup(absl::string_view token) const;

  size_t size() const { return entries_.size(); }

  // The quota fields the file sets for `principal` (unset: the default).
  struct QuotaSpec {
    std::optional<int> max_sessions;
    std::optional<double> max_steps_per_s;
  };
  const QuotaSpec* QuotaOf(absl::string_view principal) const;

 private:
  struct Entry {
    std::string token;
    Caller caller;
  };
  std::vector<Entry> entries_;
  absl::flat_hash_map<std::string, QuotaSpec> quotas_;
};

// Builds the server's TLS credentials from PEM files: the certificate chain
// and its private key, and optionally the CA that client certificates must
// chain to (then a client certificate is required and verified: mTLS).
// NOT_FOUND for an unreadable file, INVALID_ARGUMENT for one that holds no
// PEM block or a missing cert/key half.
absl::StatusOr<std::shared_ptr<grpc::ServerCredentials>> MakeServerTlsCredentials(
    const std::string& cert_file, const std::string& key_file, const std::string& client_ca_file);

struct AuthenticatorOptions {
  // Null: no tokens; every call is allowed.
  std::shared_ptr<const TokenTable> tokens;
  // Without tokens, use the verified client certificate's identity (mTLS) as
  // the principal: its subject CN, else its first URI SAN, else its first
  // DNS SAN. A call without a verified certificate or one without any of
  // these is UNAUTHENTICATED (never the anonymous principal "").
  bool client_cert_principal = false;
  // Every principal's quota, unless the tokens file sets its own.
  PrincipalQuota default_quota;
};

// Turns a call's metadata and transport into a Caller. Thread-safe, immutable.
class Authenticator {
 public:
  explicit Authenticator(AuthenticatorOptions options);

  // With a token table: the call must carry exactly one
  // "authorization: Bearer <token>" metadata entry naming a known token,
  // else UNAUTHENTICATED (the message never echoes the token). Without one:
  // the client certificate's identity if enabled (UNAUTHENTICATED without
  // one), else the anonymous principal "".
  absl::StatusOr<Caller> Authenticate(const grpc::ServerContextBase& context) const;

  // The same, from the parts (unit tests): the values of the call's
  // "authorization" metadata, and the verified client certificate's identity
  // (CN, else URI SAN, else DNS SAN; "" when none).
  absl::StatusOr<Caller> Authenticate(const std::vector<absl::string_view>& authorization,
                                      absl::string_view client_cn) const;

  bool requires_token() const { return options_.tokens != nullptr; }

  // `principal`'s quota: the tokens file's fields over default_quota.
  PrincipalQuota QuotaFor(absl::string_view principal) const;

 private:
  const AuthenticatorOptions options_;
};

}  // namespace shipctl

#endif  // SHIPCTL_SERVER_SERVICE_AUTH_H_
