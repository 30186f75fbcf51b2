#include "server/service/auth.h"

#include <cstddef>
#include <cstdint>
#include <fstream>
#include <sstream>
#include <utility>

#include "absl/strings/ascii.h"
#include "absl/strings/match.h"
#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_split.h"
#include <grpc/grpc_security_constants.h>
#include <grpcpp/security/server_credentials.h>

namespace shipctl {
namespace {

bool IsPrintableNoSpace(absl::string_view s) {
  for (char c : s) {
    if (c <= 0x20 || c > 0x7e) return false;
  }
  return true;
}

absl::StatusOr<std::string> ReadFile(const std::string& path, absl::string_view what) {
  std::ifstream in(path, std::ios::binary);
  if (!in) return absl::NotFoundError(absl::StrCat("cannot read ", what, " '", path, "'"));
  std::ostringstream contents;
  contents << in.rdbuf();
  return contents.str();
}

absl::StatusOr<std::string> ReadPem(const std::string& path, absl::string_view what) {
  absl::StatusOr<std::string> pem = ReadFile(path, what);
  if (!pem.ok()) return pem;
  if (!absl::StrContains(*pem, "-----BEGIN ")) {
    return absl::InvalidArgumentError(absl::StrCat(what, " '", path, "' holds no PEM block"));
  }
  return pem;
}

constexpr absl::string_view kMissingToken = "missing 'authorization: Bearer <token>' metadata";

}  // namespace

bool ConstantTimeEquals(absl::string_view a, absl::string_view b) {
  // Every byte of b is looked at whatever a holds; the accumulator is
  // volatile so that the compiler cannot turn the loop into an early exit.
  volatile uint8_t diff = a.size() == b.size() ? 0 : 1;
  for (size_t i = 0; i < b.size(); ++i) {
    const uint8_t ca = i < a.size() ? static_cast<uint8_t>(a[i]) : 0;
    diff = diff | static_cast<uint8_t>(ca ^ static_cast<uint8_t>(b[i]));
  }
  return diff == 0;
}

absl::StatusOr<TokenTable> TokenTable::Parse(absl::string_view text, absl::string_view source) {
  TokenTable table;
  int line_number = 0;
  for (absl::string_view line : absl::StrSplit(text, '\n')) {
    ++line_number;
    const auto error = [&](absl::string_view what) {
      return absl::InvalidArgumentError(absl::StrCat(source, ":", line_number, ": ", what));
    };
    line = absl::StripAsciiWhitespace(line);
    if (line.empty() || absl::StartsWith(line, "#")) continue;
    std::vector<absl::string_view> fields =
        absl::StrSplit(line, absl::ByAnyChar(" \t"), absl::SkipEmpty());
    // Quota options (key=value) may follow the principal, in any order.
    QuotaSpec quota;
    for (size_t i = 2; i < fields.size();) {
      const absl::string_view f = fields[i];
      const size_t eq = f.find('=');
      if (eq == absl::string_view::npos) {
        ++i;
        continue;
      }
      const absl::string_view key = f.substr(0, eq), value = f.substr(eq + 1);
      if (key == "sessions") {
        int n = 0;
        if (!absl::SimpleAtoi(value, &n) || n < 0 || n > kMaxQuotaSessions) {
          return error(absl::StrCat("sessions= wants an integer in 0..", kMaxQuotaSessions));
        }
        quota.max_sessions = n;
      } else if (key == "steps_per_s") {
        double r = 0;
        if (!absl::SimpleAtod(value, &r) || !(r >= 0) || r > kMaxQuotaStepsPerS) {
          return error(
              absl::StrCat("steps_per_s= wants a number in [0, ", kMaxQuotaStepsPerS, "]"));
        }
        quota.max_steps_per_s = r;
      } else {
        return error(absl::StrCat("unknown option '", key, "' (want sessions= or steps_per_s=)"));
      }
      fields.erase(fields.begin() + static_cast<std::ptrdiff_t>(i));
    }
    if (fields.size() < 2 || fields.size() > 3) {
      return error("want 'TOKEN PRINCIPAL [admin] [sessions=N] [steps_per_s=R]'");
    }
    const absl::string_view token = fields[0];
    const absl::string_view principal = fields[1];
    if (!IsPrintableNoSpace(token)) return error("token has a non-printable character");
    if (token.size() < kMinTokenLength) {
      return error(absl::StrCat("token shorter than ", kMinTokenLength, " characters"));
    }
    if (!IsPrintableNoSpace(principal)) {
      return error("principal has a non-printable character");
    }
    if (fields.size() == 3 && fields[2] != "admin") {
      return error(absl::StrCat("third field must be 'admin', not '", fields[2], "'"));
    }
    for (const Entry& e : table.entries_) {
      if (e.token == token) return error("duplicate token");
    }
    QuotaSpec& known = table.quotas_[std::string(principal)];
    if ((quota.max_sessions && known.max_sessions && *quota.max_sessions != *known.max_sessions) ||
        (quota.max_steps_per_s && known.max_steps_per_s &&
         *quota.max_steps_per_s != *known.max_steps_per_s)) {
      return error(absl::StrCat("quota of principal '", principal,
                                "' differs from the one given on an earlier line"));
    }
    if (quota.max_sessions) known.max_sessions = quota.max_sessions;
    if (quota.max_steps_per_s) known.max_steps_per_s = quota.max_steps_per_s;
    Entry entry;
    entry.token = std::string(token);
    entry.caller.principal = std::string(principal);
    entry.caller.admin = fields.size() == 3;
    table.entries_.push_back(std::move(entry));
  }
  if (table.entries_.empty()) {
    return absl::InvalidArgumentError(absl::StrCat(source, ": no tokens"));
  }
  return table;
}

absl::StatusOr<TokenTable> TokenTable::Load(const std::string& path) {
  absl::StatusOr<std::string> text = ReadFile(path, "tokens file");
  if (!text.ok()) return text.status();
  return Parse(*text, path);
}

const TokenTable::QuotaSpec* TokenTable::QuotaOf(absl::string_view principal) const {
  auto it = quotas_.find(principal);
  return it == quotas_.end() ? nullptr : &it->second;
}

const Caller* TokenTable::Lookup(absl::string_view token) const {
  // No early exit: every entry is compared, and the match is selected
  // without a data-dependent branch on the comparison.
  size_t match = entries_.size();
  for (size_t i = 0; i < entries_.size(); ++i) {
    const size_t equal = ConstantTimeEquals(token, entries_[i].token) ? 1 : 0;
    const size_t mask = ~(equal - 1);  // all ones iff equal
    match = (i & mask) | (match & ~mask);
  }
  return match < entries_.size() ? &entries_[match].caller : nullptr;
}

absl::StatusOr<std::shared_ptr<grpc::ServerCredentials>> MakeServerTlsCredentials(
    const std::string& cert_file, const std::string& key_file, const std::string& client_ca_file) {
  if (cert_file.empty() || key_file.empty()) {
    return absl::InvalidArgumentError("TLS needs both a certificate and a private key file");
  }
  absl::StatusOr<std::string> cert = ReadPem(cert_file, "TLS certificate");
  if (!cert.ok()) return cert.status();
  absl::StatusOr<std::string> key = ReadPem(key_file, "TLS private key");
  if (!key.ok()) return key.status();
  grpc::SslServerCredentialsOptions ssl;
  ssl.pem_key_cert_pairs.push_back({*std::move(key), *std::move(cert)});
  if (!client_ca_file.empty()) {
    absl::StatusOr<std::string> ca = ReadPem(client_ca_file, "TLS client CA");
    if (!ca.ok()) return ca.status();
    ssl.pem_root_certs = *std::move(ca);
    ssl.client_certificate_request = GRPC_SSL_REQUEST_AND_REQUIRE_CLIENT_CERTIFICATE_AND_VERIFY;
  } else {
    ssl.client_certificate_request = GRPC_SSL_DONT_REQUEST_CLIENT_CERTIFICATE;
  }
  std::shared_ptr<grpc::ServerCredentials> credentials = grpc::SslServerCredentials(ssl);
  if (credentials == nullptr) return absl::InvalidArgumentError("cannot build TLS credentials");
  return credentials;
}

Authenticator::Authenticator(AuthenticatorOptions options) : options_(std::move(options)) {}

PrincipalQuota Authenticator::QuotaFor(absl::string_view principal) const {
  PrincipalQuota quota = options_.default_quota;
  if (options_.tokens == nullptr) return quota;
  if (const TokenTable::QuotaSpec* spec = options_.tokens->QuotaOf(principal)) {
    if (spec->max_sessions) quota.max_sessions = *spec->max_sessions;
    if (spec->max_steps_per_s) quota.max_steps_per_s = *spec->max_steps_per_s;
  }
  return quota;
}

absl::StatusOr<Caller> Authenticator::Authenticate(const grpc::ServerContextBase& context) const {
  std::vector<absl::string_view> authorization;
  const auto range = context.client_metadata().equal_range("authorization");
  for (auto it = range.first; it != range.second; ++it) {
    authorization.emplace_back(it->second.data(), it->second.size());
  }
  std::string identity;
  if (options_.tokens == nullptr && options_.client_cert_principal) {
    const std::shared_ptr<const grpc::AuthContext> auth = context.auth_context();
    if (auth != nullptr && auth->IsPeerAuthenticated()) {
      // The subject's CN, else the first URI SAN (e.g. a SPIFFE id), else the
      // first DNS SAN: a certificate without any has no identity.
      for (const char* property :
           {GRPC_X509_CN_PROPERTY_NAME, GRPC_PEER_URI_PROPERTY_NAME, GRPC_PEER_DNS_PROPERTY_NAME}) {
        for (const grpc::string_ref& value : auth->FindPropertyValues(property)) {
          if (value.empty()) continue;
          identity.assign(value.data(), value.size());
          break;
        }
        if (!identity.empty()) break;
      }
    }
  }
  return Authenticate(authorization, identity);
}

absl::StatusOr<Caller> Authenticator::Authenticate(
    const std::vector<absl::string_view>& authorization, absl::string_view client_cn) const {
  if (options_.tokens == nullptr) {
    Caller caller;
    if (options_.client_cert_principal) {
      // "" is the anonymous principal, which owns the sessions of servers
      // without authentication (and their state files): never hand it out
      // for a certificate.
      if (client_cn.empty()) {
        return absl::UnauthenticatedError(
            "the client certificate has no identity: no subject CN and no URI or DNS subject "
            "alternative name");
      }
      caller.principal = std::string(client_cn);
    }
    return caller;
  }
  if (authorization.empty()) return absl::UnauthenticatedError(kMissingToken);
  if (authorization.size() > 1) {
    return absl::UnauthenticatedError("more than one 'authorization' metadata entry");
  }
  absl::string_view value = absl::StripAsciiWhitespace(authorization.front());
  constexpr absl::string_view kScheme = "bearer ";
  if (value.size() <= kScheme.size() || !absl::StartsWithIgnoreCase(value, kScheme)) {
    return absl::UnauthenticatedError("authorization metadata is not 'Bearer <token>'");
  }
  value.remove_prefix(kScheme.size());
  const Caller* caller = options_.tokens->Lookup(absl::StripLeadingAsciiWhitespace(value));
  if (caller == nullptr) return absl::UnauthenticatedError("invalid bearer token");
  return *caller;
}

}  // namespace shipctl
