#include "server/service/quota.h"

#include <algorithm>
#include <cmath>
#include <cstdint>

#include "absl/strings/cord.h"
#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"

namespace shipctl {
namespace {

// Payload type URLs of the marks (absl::Status payloads never leave the
// process: ToGrpcStatus keeps only the code and message).
constexpr char kQuotaPayload[] = "type.shipctl/principal_quota";
constexpr char kRetryAfterPayload[] = "type.shipctl/retry_after_ms";

}  // namespace

absl::Status QuotaExceededError(absl::string_view message) {
  absl::Status status = absl::ResourceExhaustedError(message);
  status.SetPayload(kQuotaPayload, absl::Cord());
  return status;
}

bool IsQuotaExceeded(const absl::Status& status) {
  return status.code() == absl::StatusCode::kResourceExhausted &&
         status.GetPayload(kQuotaPayload).has_value();
}

absl::Status WithRetryAfter(absl::Status status, absl::Duration after) {
  const int64_t ms =
      std::max<int64_t>(0, absl::ToInt64Milliseconds(absl::Ceil(after, absl::Milliseconds(1))));
  status.SetPayload(kRetryAfterPayload, absl::Cord(absl::StrCat(ms)));
  return status;
}

std::optional<absl::Duration> RetryAfter(const absl::Status& status) {
  const auto payload = status.GetPayload(kRetryAfterPayload);
  int64_t ms = 0;
  if (!payload.has_value() || !absl::SimpleAtoi(std::string(*payload), &ms)) return std::nullopt;
  return absl::Milliseconds(ms);
}

bool StepRateLimiter::TryAcquire(const std::string& principal, double steps_per_s, absl::Time now,
                                 absl::Duration* retry_after) {
  if (!(steps_per_s > 0)) return true;
  const double capacity = std::max(1.0, steps_per_s);
  std::lock_guard<std::mutex> lock(mu_);
  auto [it, inserted] = buckets_.try_emplace(principal);
  Bucket& b = it->second;
  if (inserted) {
    b.tokens = capacity;
  } else {
    // A clock that steps back refills nothing.
    const double elapsed = std::max(0.0, absl::ToDoubleSeconds(now - b.last));
    b.tokens = std::min(capacity, b.tokens + elapsed * steps_per_s);
  }
  b.last = std::max(b.last, now);
  if (b.tokens >= 1) {
    b.tokens -= 1;
    return true;
  }
  if (retry_after != nullptr) *retry_after = absl::Seconds((1 - b.tokens) / steps_per_s);
  return false;
}

}  // namespace shipctl
