// Per-principal quotas: how many live sessions, and how many steps a second,
// one principal (a tenant, auth.h) may use, so that one tenant cannot take
// the server-wide limits (--max_sessions, --max_inflight_steps) from the
// others. Set per principal in the tokens file or for every principal by
// flags (AuthenticatorOptions::default_quota); a refusal is
// RESOURCE_EXHAUSTED for that principal only, counted in
// shipctl_requests_shed_total{reason="principal_sessions"|"principal_step_rate"}.
#ifndef SHIPCTL_SERVER_SERVICE_QUOTA_H_
#define SHIPCTL_SERVER_SERVICE_QUOTA_H_

#include <mutex>
#include <optional>
#include <string>

#include "absl/base/thread_annotations.h"
#include "absl/container/flat_hash_map.h"
#include "absl/status/status.h"
#include "absl/strings/string_view.h"
#include "absl/time/time.h"

namespace shipctl {

struct PrincipalQuota {
  // Live sessions the principal may own at once (CreateSession and
  // ImportSession beyond it are RESOURCE_EXHAUSTED). 0: no cap.
  int max_sessions = 0;
  // Steps a second over all its sessions, unary and stream, retries
  // included: a token bucket that holds one second's worth (at least one
  // step) and refills at this rate. 0: no cap.
  double max_steps_per_s = 0;
};

// Trailing metadata of a RESOURCE_EXHAUSTED that is worth retrying after a
// back-off (overload shedding, a principal's step rate): the server's hint,
// in whole milliseconds, of how long to wait (0: the client's own back-off).
// Its absence means that a retry cannot help (the session limit, a message
// too large). The client library has the same name (kRetryAfterHeader).
inline constexpr char kRetryAfterMetadata[] = "x-shipctl-retry-after-ms";

// RESOURCE_EXHAUSTED marked as a per-principal quota refusal.
absl::Status QuotaExceededError(absl::string_view message);
bool IsQuotaExceeded(const absl::Status& status);

// `status` marked as worth retrying after `after` (kRetryAfterMetadata).
absl::Status WithRetryAfter(absl::Status status, absl::Duration after);
// The mark, if any.
std::optional<absl::Duration> RetryAfter(const absl::Status& status);

// Token buckets per principal for PrincipalQuota::max_steps_per_s.
// Thread-safe (one mutex, held for a map lookup and a few flops).
class StepRateLimiter {
 public:
  // Takes one step from `principal`'s bucket at `now`. False when it is
  // empty; then `*retry_after` (if given) is the time until it holds a step
  // again. A rate <= 0 always allows.
  bool TryAcquire(const std::string& principal, double steps_per_s, absl::Time now,
                  absl::Duration* retry_after = nullptr);

 private:
  struct Bucket {
    double tokens = 0;
    absl::Time last;
  };
  std::mutex mu_;
  absl::flat_hash_map<std::string, Bucket> buckets_ ABSL_GUARDED_BY(mu_);
};

}  // namespace shipctl

#endif  // SHIPCTL_SERVER_SERVICE_QUOTA_H_
