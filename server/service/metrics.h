// Server metrics, exposed in the Prometheus text format on a separate HTTP
// port (--metrics_listen) by MetricsEndpoint below:
//
//   shipctl_build_info{version,git}            1; the version line's parts (common/version.h)
//   shipctl_rpcs_total{method,code}            finished RPCs (a Control stream counts once)
//   shipctl_rpc_duration_seconds{method}       unary RPC latency (histogram)
//   shipctl_steps_total{transport,code}        control cycles, transport = unary | stream
//   shipctl_step_duration_seconds{transport}   server time per control cycle (histogram)
//   shipctl_solver_failures_total              fresh replies with fallback or a failed solve
//   shipctl_pose_rejections_total              fresh replies whose measured pose was an outlier
//   shipctl_estimate_resets_total              fresh replies whose estimates were re-initialised
//   shipctl_active_sessions                    live sessions
//   shipctl_open_streams                       open Control streams
//   shipctl_sessions_reaped_total              sessions closed for idleness
//   shipctl_requests_shed_total{method,reason} requests refused unprocessed: reason =
//                                              deadline_expired (DEADLINE_EXCEEDED),
//                                              max_streams | max_inflight_steps |
//                                              principal_sessions |
//                                              principal_step_rate
//                                              (RESOURCE_EXHAUSTED)
// With a shared session store (--session_store) also:
//   shipctl_store_up                           1 when the last store round trip succeeded
//   shipctl_store_ops_total{op,result}         store round trips, result = ok | error
//   shipctl_store_op_duration_seconds{op}      their latency (histogram)
//   shipctl_store_takeovers_total              sessions this replica took over from the store
//   shipctl_store_fenced_writes_total          writes refused: another replica had taken the
//                                              session over (this replica's copy dropped)
//   shipctl_store_dropped_copies_total{reason} copies dropped after a refused write:
//                                              fenced | gone | store_error
// and the process_* series of process_metrics.h.
//
// The endpoint serves exactly these: not prometheus-cpp's Exposer, whose
// endpoint adds its own exposer_* series (one a Summary whose quantiles are
// NaN until its first observation). No series here is ever NaN: histograms
// have fixed buckets and a sum that starts at 0.
//
// The values live in fixed arrays of atomics owned here (a prometheus
// Collectable), not in prometheus-cpp's metric objects: recording is
// lock-free, and nothing on the hot path runs inside Debian's uninstrumented
// prometheus libraries, whose internal mutexes ThreadSanitizer cannot follow.
#ifndef SHIPCTL_SERVER_SERVICE_METRICS_H_
#define SHIPCTL_SERVER_SERVICE_METRICS_H_

#include <array>
#include <atomic>
#include <cstddef>
#include <cstdint>
#include <functional>
#include <memory>
#include <string>
#include <utility>
#include <vector>

#include "absl/status/statusor.h"
#include "absl/strings/string_view.h"
#include "absl/time/time.h"
#include "prometheus/collectable.h"
#include "prometheus/metric_family.h"
#include <grpcpp/support/status.h>

#include "shipctl/v1/control_service.pb.h"

class CivetServer;

namespace shipctl {

enum class RpcMethod {
  kCreateSession,
  kStep,
  kControl,
  kGetSession,
  kListSessions,
  kUpdateSession,
  kCloseSession,
  kExportSession,
  kImportSession,
};
inline constexpr int kRpcMethodCount = 9;
absl::string_view RpcMethodName(RpcMethod method);

enum class StepTransport { kUnary, kStream };
inline constexpr int kStepTransportCount = 2;

// Why a request was refused before any work was done on it (load shedding,
// and a principal's quotas: quota.h).
enum class ShedReason {
  kDeadlineExpired,
  kMaxStreams,
  kMaxInflightSteps,
  kPrincipalSessions,
  kPrincipalStepRate,
};
inline constexpr int kShedReasonCount = 5;
absl::string_view ShedReasonName(ShedReason reason);

// Canonical name of a status code ("OK", "INVALID_ARGUMENT", ...), the `code` label.
absl::string_view StatusCodeName(grpc::StatusCode code);

// Whether a (fresh) reply counts as a solver failure: the controller fell
// back to the previous input, or the solver ran and did not reach OPTIMAL.
bool IsSolverFailure(const v1::StepReply& reply);

// A latency histogram with fixed buckets (50 us x 2.5^i up to ~7 s, then
// +Inf); Observe is lock-free.
class LatencyHistogram {
 public:
  LatencyHistogram();
  void Observe(absl::Duration latency);
  // Cumulative buckets as Prometheus wants them; sample_count is the +Inf bucket.
  prometheus::ClientMetric::Histogram Snapshot() const;
  static const std::vector<double>& UpperBounds();  // seconds, without +Inf

 private:
  static constexpr int kBuckets = 14;
  std::array<std::atomic<uint64_t>, kBuckets + 1> counts_;  // per bucket, last is +Inf
  std::atomic<int64_t> sum_ns_{0};
};

// Thread-safe, lock-free recording. Owned by a shared_ptr, shared with the
// MetricsEndpoint.
class Metrics final : public prometheus::Collectable {
 public:
  Metrics();
  Metrics(const Metrics&) = delete;
  Metrics& operator=(const Metrics&) = delete;

  // `latency` only feeds the histogram for unary methods (a stream's
  // lifetime is not a latency).
  void RecordRpc(RpcMethod method, grpc::StatusCode code, absl::Duration latency);
  void RecordStep(StepTransport transport, grpc::StatusCode code, absl::Duration latency);
  // Call for fresh (not replayed) successful replies.
  void RecordStepReply(const v1::StepReply& reply);
  void SetActiveSessions(size_t n);
  void SessionReaped();
  void StreamOpened();
  void StreamClosed();
  // A request refused unprocessed (also counted by RecordRpc/RecordStep
  // under its status code).
  void RecordShed(RpcMethod method, ShedReason reason);

  // Shared session store. The store series appear once EnableStore() was
  // called (a server without a store exports none).
  void EnableStore();
  // `op`: one of StoreOpNames() (others are ignored).
  void RecordStoreOp(absl::string_view op, bool ok, absl::Duration latency);
  void SetStoreUp(bool up);
  void StoreTakeover();
  enum class DroppedCopy { kFenced, kGone, kStoreError };
  void StoreDroppedCopy(DroppedCopy reason);
  static const std::vector<std::string>& StoreOpNames();

  // prometheus::Collectable: the current values. Series with a zero count
  // are left out until they first happen.
  std::vector<prometheus::MetricFamily> Collect() const override;
  // Collect() in the Prometheus text format (what /metrics serves).
  std::string TextFormat() const;

 private:
  static constexpr int kCodes = 17;  // canonical status codes 0..16
  using CodeCounters = std::array<std::atomic<uint64_t>, kCodes>;

  std::array<CodeCounters, kRpcMethodCount> rpcs_{};
  std::array<LatencyHistogram, kRpcMethodCount> rpc_latency_;
  std::array<CodeCounters, kStepTransportCount> steps_{};
  std::array<LatencyHistogram, kStepTransportCount> step_latency_;
  void CollectStore(std::vector<prometheus::MetricFamily>* out) const;
  static constexpr int kStoreOps = 9;
  std::atomic<bool> store_enabled_{false};
  std::atomic<bool> store_up_{false};
  std::array<std::array<std::atomic<uint64_t>, 2>, kStoreOps> store_ops_{};
  std::array<LatencyHistogram, kStoreOps> store_latency_;
  std::atomic<uint64_t> store_takeovers_{0};
  std::array<std::atomic<uint64_t>, 3> store_dropped_{};
  std::atomic<uint64_t> solver_failures_{0};
  std::atomic<uint64_t> pose_rejections_{0};
  std::atomic<uint64_t> estimate_resets_{0};
  std::atomic<int64_t> active_sessions_{0};
  std::atomic<int64_t> open_streams_{0};
  std::atomic<uint64_t> sessions_reaped_{0};
  std::array<std::array<std::atomic<uint64_t>, kShedReasonCount>, kRpcMethodCount> shed_{};
};

// A GET request as an HttpRoute sees it.
struct HttpRequest {
  std::string path;                        // decoded, without the query
  std::string query;                       // after '?', as sent ("" when none)
  std::vector<std::string> authorization;  // the values of its Authorization headers
};
struct HttpResponse {
  int status = 200;
  std::string content_type = "application/json";
  std::string body;
  std::vector<std::pair<std::string, std::string>> headers;  // more header lines
};
// More paths on the metrics endpoint's listener (the live view: live_view.h).
// `path` as civetweb matches it: "/api" serves /api and everything under
// /api/. The handler must be thread-safe (the endpoint's threads call it);
// other methods than GET are refused (405).
struct HttpRoute {
  std::string path;
  std::function<HttpResponse(const HttpRequest&)> handler;
};

// Serves collectables at http://<listen>/metrics (GET; text format 0.0.4),
// and the routes, on kHttpThreads civetweb threads; /metrics calls the
// collectables' Collect() at each scrape.
class MetricsEndpoint {
 public:
  ~MetricsEndpoint();
  MetricsEndpoint(const MetricsEndpoint&) = delete;
  MetricsEndpoint& operator=(const MetricsEndpoint&) = delete;

  // The bound ports (the one picked for port 0).
  std::vector<int> ListeningPorts() const;

 private:
  friend absl::StatusOr<std::unique_ptr<MetricsEndpoint>> ServeMetrics(
      const std::string& listen, std::vector<std::shared_ptr<prometheus::Collectable>> collectables,
      std::vector<HttpRoute> routes);
  class Handler;
  class RouteHandler;
  MetricsEndpoint() = default;
  std::unique_ptr<Handler> handler_;
  std::vector<std::unique_ptr<RouteHandler>> route_handlers_;
  std::unique_ptr<CivetServer> server_;  // destroyed first: it calls the handlers
};

// Threads serving HTTP: a browser's polling, or a client slow to send its
// request (civetweb gives it request_timeout_ms), does not hold up a scrape.
inline constexpr int kHttpThreads = 4;

// Serves `collectables` at http://<listen>/metrics, one exposition of all
// their families in order, and `routes`. `listen` is HOST:PORT (port 0 picks one: see
// ListeningPorts). UNAVAILABLE if it cannot bind.
absl::StatusOr<std::unique_ptr<MetricsEndpoint>> ServeMetrics(
    const std::string& listen, std::vector<std::shared_ptr<prometheus::Collectable>> collectables,
    std::vector<HttpRoute> routes = {});

// The text format of `collectables`' families, as /metrics serves them.
std::string TextFormat(const std::vector<std::shared_ptr<prometheus::Collectable>>& collectables);

}  // namespace shipctl

#endif  // SHIPCTL_SERVER_SERVICE_METRICS_H_
