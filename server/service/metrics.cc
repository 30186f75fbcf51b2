#include "server/service/metrics.h"

#include <exception>
#include <limits>
#include <sstream>
#include <string>
#include <utility>
#include <vector>

#include "CivetServer.h"
#include "absl/strings/ascii.h"
#include "absl/strings/match.h"
#include "absl/strings/str_cat.h"
#include "common/status_mapping.h"
#include "common/version.h"
#include "prometheus/text_serializer.h"
#include "server/service/ship_server.h"  // IsLoopbackHost, SplitHostPort

namespace shipctl {
namespace {

constexpr int kCanonicalCodes = kCanonicalCodeCount;

int CodeIndex(grpc::StatusCode code) {
  const int c = static_cast<int>(code);
  return c >= 0 && c < kCanonicalCodes ? c : static_cast<int>(grpc::StatusCode::UNKNOWN);
}

constexpr absl::string_view kTransportNames[kStepTransportCount] = {"unary", "stream"};

prometheus::MetricFamily Family(std::string name, std::string help, prometheus::MetricType type) {
  prometheus::MetricFamily family;
  family.name = std::move(name);
  family.help = std::move(help);
  family.type = type;
  return family;
}

prometheus::ClientMetric Sample(std::vector<prometheus::ClientMetric::Label> labels) {
  prometheus::ClientMetric m;
  m.label = std::move(labels);
  return m;
}

// One family with one unlabelled sample.
void AddScalar(std::vector<prometheus::MetricFamily>* out, std::string name, std::string help,
               prometheus::MetricType type, double value) {
  auto family = Family(std::move(name), std::move(help), type);
  auto sample = Sample({});
  if (type == prometheus::MetricType::Counter) {
    sample.counter.value = value;
  } else {
    sample.gauge.value = value;
  }
  family.metric.push_back(std::move(sample));
  out->push_back(std::move(family));
}

}  // namespace

absl::string_view RpcMethodName(RpcMethod method) {
  switch (method) {
    case RpcMethod::kCreateSession:
      return "CreateSession";
    case RpcMethod::kStep:
      return "Step";
    case RpcMethod::kControl:
      return "Control";
    case RpcMethod::kGetSession:
      return "GetSession";
    case RpcMethod::kListSessions:
      return "ListSessions";
    case RpcMethod::kUpdateSession:
      return "UpdateSession";
    case RpcMethod::kCloseSession:
      return "CloseSession";
    case RpcMethod::kExportSession:
      return "ExportSession";
    case RpcMethod::kImportSession:
      return "ImportSession";
  }
  return "unknown";
}

absl::string_view ShedReasonName(ShedReason reason) {
  switch (reason) {
    case ShedReason::kDeadlineExpired:
      return "deadline_expired";
    case ShedReason::kMaxStreams:
      return "max_streams";
    case ShedReason::kMaxInflightSteps:
      return "max_inflight_steps";
    case ShedReason::kPrincipalSessions:
      return "principal_sessions";
    case ShedReason::kPrincipalStepRate:
      return "principal_step_rate";
  }
  return "unknown";
}

absl::string_view StatusCodeName(grpc::StatusCode code) {
  return CanonicalCodeName(CodeIndex(code));
}

bool IsSolverFailure(const v1::StepReply& reply) {
  if (reply.fallback()) return true;
  // NOT_RUN: a baseline controller or no state estimate yet, not a failure.
  return reply.solver_status() == v1::SOLVER_STATUS_ITERATION_LIMIT ||
         reply.solver_status() == v1::SOLVER_STATUS_INFEASIBLE;
}

// ---------------------------------------------------------------- LatencyHistogram

LatencyHistogram::LatencyHistogram() {
  for (auto& c : counts_) c.store(0, std::memory_order_relaxed);
}

const std::vector<double>& LatencyHistogram::UpperBounds() {
  static const auto* const bounds = [] {
    auto* b = new std::vector<double>;
    double edge = 50e-6;
    for (int i = 0; i < kBuckets; ++i, edge *= 2.5) b->push_back(edge);
    return b;
  }();
  return *bounds;
}

void LatencyHistogram::Observe(absl::Duration latency) {
  const double s = absl::ToDoubleSeconds(latency);
  const std::vector<double>& bounds = UpperBounds();
  int i = 0;
  while (i < kBuckets && s > bounds[i]) ++i;
  counts_[i].fetch_add(1, std::memory_order_relaxed);
  sum_ns_.fetch_add(absl::ToInt64Nanoseconds(latency), std::memory_order_relaxed);
}

prometheus::ClientMetric::Histogram LatencyHistogram::Snapshot() const {
  prometheus::ClientMetric::Histogram h;
  const std::vector<double>& bounds = UpperBounds();
  uint64_t cumulative = 0;
  for (int i = 0; i <= kBuckets; ++i) {
    cumulative += counts_[i].load(std::memory_order_relaxed);
    prometheus::ClientMetric::Bucket bucket;
    bucket.cumulative_count = cumulative;
    bucket.upper_bound = i < kBuckets ? bounds[i] : std::numeric_limits<double>::infinity();
    h.bucket.push_back(bucket);
  }
  h.sample_count = cumulative;
  h.sample_sum = static_cast<double>(sum_ns_.load(std::memory_order_relaxed)) * 1e-9;
  return h;
}

// ---------------------------------------------------------------- Metrics

Metrics::Metrics() {
  for (auto& per_method : rpcs_) {
    for (auto& c : per_method) c.store(0, std::memory_order_relaxed);
  }
  for (auto& per_transport : steps_) {
    for (auto& c : per_transport) c.store(0, std::memory_order_relaxed);
  }
  for (auto& per_method : shed_) {
    for (auto& c : per_method) c.store(0, std::memory_order_relaxed);
  }
}

void Metrics::RecordRpc(RpcMethod method, grpc::StatusCode code, absl::Duration latency) {
  const int m = static_cast<int>(method);
  rpcs_[m][CodeIndex(code)].fetch_add(1, std::memory_order_relaxed);
  if (method != RpcMethod::kControl) rpc_latency_[m].Observe(latency);
}

void Metrics::RecordStep(StepTransport transport, grpc::StatusCode code, absl::Duration latency) {
  const int t = static_cast<int>(transport);
  steps_[t][CodeIndex(code)].fetch_add(1, std::memory_order_relaxed);
  step_latency_[t].Observe(latency);
}

void Metrics::RecordStepReply(const v1::StepReply& reply) {
  if (IsSolverFailure(reply)) solver_failures_.fetch_add(1, std::memory_order_relaxed);
  if (reply.pose_rejected()) pose_rejections_.fetch_add(1, std::memory_order_relaxed);
  if (reply.estimates_reset()) estimate_resets_.fetch_add(1, std::memory_order_relaxed);
}

void Metrics::SetActiveSessions(size_t n) {
  active_sessions_.store(static_cast<int64_t>(n), std::memory_order_relaxed);
}
void Metrics::SessionReaped() { sessions_reaped_.fetch_add(1, std::memory_order_relaxed); }
void Metrics::StreamOpened() { open_streams_.fetch_add(1, std::memory_order_relaxed); }
void Metrics::StreamClosed() { open_streams_.fetch_sub(1, std::memory_order_relaxed); }
void Metrics::RecordShed(RpcMethod method, ShedReason reason) {
  shed_[static_cast<int>(method)][static_cast<int>(reason)].fetch_add(1, std::memory_order_relaxed);
}

const std::vector<std::string>& Metrics::StoreOpNames() {
  // The operations of SharedSessionStore, as RedisStoreOptions::on_op names them.
  static const std::vector<std::string> names = {"insert", "claim", "save", "load", "summary",
                                                 "remove", "list",  "ping", "epoch"};
  return names;
}

void Metrics::EnableStore() { store_enabled_.store(true, std::memory_order_relaxed); }

void Metrics::RecordStoreOp(absl::string_view op, bool ok, absl::Duration latency) {
  const std::vector<std::string>& names = StoreOpNames();
  for (int i = 0; i < kStoreOps && i < static_cast<int>(names.size()); ++i) {
    if (names[i] != op) continue;
    store_ops_[i][ok ? 0 : 1].fetch_add(1, std::memory_order_relaxed);
    store_latency_[i].Observe(latency);
    break;
  }
  SetStoreUp(ok);
}

void Metrics::SetStoreUp(bool up) { store_up_.store(up, std::memory_order_relaxed); }
void Metrics::StoreTakeover() { store_takeovers_.fetch_add(1, std::memory_order_relaxed); }
void Metrics::StoreDroppedCopy(DroppedCopy reason) {
  store_dropped_[static_cast<int>(reason)].fetch_add(1, std::memory_order_relaxed);
}

std::vector<prometheus::MetricFamily> Metrics::Collect() const {
  using prometheus::MetricType;
  std::vector<prometheus::MetricFamily> out;

  auto build = Family("shipctl_build_info",
                      "1, labelled with the version and git describe of this ship_server",
                      MetricType::Gauge);
  auto build_sample =
      Sample({{"git", std::string(GitDescribe())}, {"version", std::string(ProjectVersion())}});
  build_sample.gauge.value = 1;
  build.metric.push_back(std::move(build_sample));
  out.push_back(std::move(build));

  auto rpcs = Family("shipctl_rpcs_total",
                     "Finished RPCs by method and status code (a Control stream counts once)",
                     MetricType::Counter);
  auto rpc_latency = Family("shipctl_rpc_duration_seconds", "Server-side latency of unary RPCs",
                            MetricType::Histogram);
  for (int m = 0; m < kRpcMethodCount; ++m) {
    const std::string method(RpcMethodName(static_cast<RpcMethod>(m)));
    for (int c = 0; c < kCodes; ++c) {
      const uint64_t n = rpcs_[m][c].load(std::memory_order_relaxed);
      if (n == 0) continue;
      auto sample = Sample({{"code", std::string(StatusCodeName(static_cast<grpc::StatusCode>(c)))},
                            {"method", method}});
      sample.counter.value = static_cast<double>(n);
      rpcs.metric.push_back(std::move(sample));
    }
    prometheus::ClientMetric::Histogram h = rpc_latency_[m].Snapshot();
    if (h.sample_count == 0) continue;
    auto sample = Sample({{"method", method}});
    sample.histogram = std::move(h);
    rpc_latency.metric.push_back(std::move(sample));
  }
  out.push_back(std::move(rpcs));
  out.push_back(std::move(rpc_latency));

  auto steps = Family("shipctl_steps_total",
                      "Control cycles by transport (unary Step or Control stream) and code",
                      MetricType::Counter);
  auto step_latency = Family("shipctl_step_duration_seconds", "Server-side time per control cycle",
                             MetricType::Histogram);
  for (int t = 0; t < kStepTransportCount; ++t) {
    const std::string transport(kTransportNames[t]);
    for (int c = 0; c < kCodes; ++c) {
      const uint64_t n = steps_[t][c].load(std::memory_order_relaxed);
      if (n == 0) continue;
      auto sample = Sample({{"code", std::string(StatusCodeName(static_cast<grpc::StatusCode>(c)))},
                            {"transport", transport}});
      sample.counter.value = static_cast<double>(n);
      steps.metric.push_back(std::move(sample));
    }
    prometheus::ClientMetric::Histogram h = step_latency_[t].Snapshot();
    if (h.sample_count == 0) continue;
    auto sample = Sample({{"transport", transport}});
    sample.histogram = std::move(h);
    step_latency.metric.push_back(std::move(sample));
  }
  out.push_back(std::move(steps));
  out.push_back(std::move(step_latency));

  auto shed = Family("shipctl_requests_shed_total",
                     "Requests refused unprocessed: deadline already expired, or over a limit",
                     MetricType::Counter);
  for (int m = 0; m < kRpcMethodCount; ++m) {
    for (int r = 0; r < kShedReasonCount; ++r) {
      const uint64_t n = shed_[m][r].load(std::memory_order_relaxed);
      if (n == 0) continue;
      auto sample = Sample({{"method", std::string(RpcMethodName(static_cast<RpcMethod>(m)))},
                            {"reason", std::string(ShedReasonName(static_cast<ShedReason>(r)))}});
      sample.counter.value = static_cast<double>(n);
      shed.metric.push_back(std::move(sample));
    }
  }
  out.push_back(std::move(shed));

  const auto scalar = [&out](std::string name, std::string help, MetricType type, double value) {
    AddScalar(&out, std::move(name), std::move(help), type, value);
  };
  scalar("shipctl_solver_failures_total",
         "Steps whose solver failed or that kept the previous input", MetricType::Counter,
         static_cast<double>(solver_failures_.load(std::memory_order_relaxed)));
  scalar("shipctl_pose_rejections_total",
         "Steps whose measured pose the pose gate rejected as an outlier (dead-reckoned instead)",
         MetricType::Counter,
         static_cast<double>(pose_rejections_.load(std::memory_order_relaxed)));
  scalar("shipctl_estimate_resets_total",
         "Steps at which a session re-initialised its state and disturbance estimates",
         MetricType::Counter,
         static_cast<double>(estimate_resets_.load(std::memory_order_relaxed)));
  scalar("shipctl_active_sessions", "Live controller sessions", MetricType::Gauge,
         static_cast<double>(active_sessions_.load(std::memory_order_relaxed)));
  scalar("shipctl_open_streams", "Open Control streams", MetricType::Gauge,
         static_cast<double>(open_streams_.load(std::memory_order_relaxed)));
  scalar("shipctl_sessions_reaped_total", "Sessions closed by the idle-timeout reaper",
         MetricType::Counter,
         static_cast<double>(sessions_reaped_.load(std::memory_order_relaxed)));
  if (store_enabled_.load(std::memory_order_relaxed)) CollectStore(&out);
  return out;
}

void Metrics::CollectStore(std::vector<prometheus::MetricFamily>* out) const {
  using prometheus::MetricType;
  const auto scalar = [out](std::string name, std::string help, MetricType type, double value) {
    AddScalar(out, std::move(name), std::move(help), type, value);
  };
  scalar("shipctl_store_up", "1 when the last round trip to the session store succeeded",
         MetricType::Gauge, store_up_.load(std::memory_order_relaxed) ? 1.0 : 0.0);
  auto ops = Family("shipctl_store_ops_total", "Session store round trips by operation and result",
                    MetricType::Counter);
  auto latency = Family("shipctl_store_op_duration_seconds", "Latency of session store round trips",
                        MetricType::Histogram);
  const std::vector<std::string>& names = StoreOpNames();
  for (int i = 0; i < kStoreOps; ++i) {
    for (int r = 0; r < 2; ++r) {
      const uint64_t n = store_ops_[i][r].load(std::memory_order_relaxed);
      if (n == 0) continue;
      auto sample = Sample({{"op", names[i]}, {"result", r == 0 ? "ok" : "error"}});
      sample.counter.value = static_cast<double>(n);
      ops.metric.push_back(std::move(sample));
    }
    prometheus::ClientMetric::Histogram h = store_latency_[i].Snapshot();
    if (h.sample_count == 0) continue;
    auto sample = Sample({{"op", names[i]}});
    sample.histogram = std::move(h);
    latency.metric.push_back(std::move(sample));
  }
  out->push_back(std::move(ops));
  out->push_back(std::move(latency));
  scalar("shipctl_store_takeovers_total", "Sessions this replica took over from the session store",
         MetricType::Counter,
         static_cast<double>(store_takeovers_.load(std::memory_order_relaxed)));
  scalar("shipctl_store_fenced_writes_total",
         "Writes the store refused because another replica had taken the session over",
         MetricType::Counter,
         static_cast<double>(store_dropped_[0].load(std::memory_order_relaxed)));
  auto dropped =
      Family("shipctl_store_dropped_copies_total",
             "Session copies dropped after the store refused their write", MetricType::Counter);
  constexpr const char* kReasons[] = {"fenced", "gone", "store_error"};
  for (int r = 0; r < 3; ++r) {
    auto sample = Sample({{"reason", kReasons[r]}});
    sample.counter.value = static_cast<double>(store_dropped_[r].load(std::memory_order_relaxed));
    dropped.metric.push_back(std::move(sample));
  }
  out->push_back(std::move(dropped));
}

std::string Metrics::TextFormat() const {
  std::ostringstream out;
  prometheus::TextSerializer().Serialize(out, Collect());
  return out.str();
}

std::string TextFormat(const std::vector<std::shared_ptr<prometheus::Collectable>>& collectables) {
  std::vector<prometheus::MetricFamily> families;
  for (const auto& collectable : collectables) {
    std::vector<prometheus::MetricFamily> some = collectable->Collect();
    families.insert(families.end(), std::make_move_iterator(some.begin()),
                    std::make_move_iterator(some.end()));
  }
  std::ostringstream out;
  prometheus::TextSerializer().Serialize(out, families);
  return out.str();
}

// ---------------------------------------------------------------- MetricsEndpoint

class MetricsEndpoint::Handler final : public CivetHandler {
 public:
  explicit Handler(std::vector<std::shared_ptr<prometheus::Collectable>> collectables)
      : collectables_(std::move(collectables)) {}

  bool handleGet(CivetServer* /*server*/, mg_connection* conn) override {
    const std::string body = TextFormat(collectables_);
    mg_printf(conn,
              "HTTP/1.1 200 OK\r\n"
              "Content-Type: text/plain; version=0.0.4; charset=utf-8\r\n"
              "Content-Length: %zu\r\n\r\n",
              body.size());
    mg_write(conn, body.data(), body.size());
    return true;
  }

 private:
  const std::vector<std::shared_ptr<prometheus::Collectable>> collectables_;
};

class MetricsEndpoint::RouteHandler final : public CivetHandler {
 public:
  RouteHandler(HttpRoute route, bool loopback_only)
      : route_(std::move(route)), loopback_only_(loopback_only) {}
  const std::string& path() const { return route_.path; }

  bool handleGet(CivetServer* /*server*/, mg_connection* conn) override {
    const mg_request_info* info = mg_get_request_info(conn);
    if (loopback_only_) {
      // DNS rebinding: a web page elsewhere can make the operator's browser
      // send requests to 127.0.0.1 under a name of its own; on a loopback
      // listener only loopback names are served.
      const char* host = mg_get_header(conn, "Host");
      if (host != nullptr && !IsLoopbackHostHeader(host)) {
        HttpResponse response;
        response.status = 403;
        response.body = R"({"error": "this listener is on loopback: use a loopback host name"})";
        Send(conn, response);
        return true;
      }
    }
    HttpRequest request;
    if (info->local_uri != nullptr) request.path = info->local_uri;
    if (info->query_string != nullptr) request.query = info->query_string;
    for (int i = 0; i < info->num_headers; ++i) {
      if (mg_strcasecmp(info->http_headers[i].name, "Authorization") == 0) {
        request.authorization.emplace_back(info->http_headers[i].value);
      }
    }
    Send(conn, route_.handler(request));
    return true;
  }
  bool handlePost(CivetServer* s, mg_connection* conn) override { return NotAllowed(s, conn); }
  bool handlePut(CivetServer* s, mg_connection* conn) override { return NotAllowed(s, conn); }
  bool handleDelete(CivetServer* s, mg_connection* conn) override { return NotAllowed(s, conn); }
  bool handlePatch(CivetServer* s, mg_connection* conn) override { return NotAllowed(s, conn); }

 private:
  static bool NotAllowed(CivetServer* /*server*/, mg_connection* conn) {
    HttpResponse response;
    response.status = 405;
    response.body = R"({"error": "only GET is served here"})";
    response.headers.emplace_back("Allow", "GET");
    Send(conn, response);
    return true;
  }
  static void Send(mg_connection* conn, const HttpResponse& response) {
    std::string head = absl::StrCat("HTTP/1.1 ", response.status, " ",
                                    mg_get_response_code_text(conn, response.status),
                                    "\r\nContent-Type: ", response.content_type,
                                    "\r\nContent-Length: ", response.body.size(), "\r\n");
    for (const auto& [name, value] : response.headers) {
      absl::StrAppend(&head, name, ": ", value, "\r\n");
    }
    absl::StrAppend(&head, "\r\n");
    mg_write(conn, head.data(), head.size());
    mg_write(conn, response.body.data(), response.body.size());
  }
  // "localhost[:port]", "127.x.y.z[:port]", "[::1][:port]".
  static bool IsLoopbackHostHeader(absl::string_view host) {
    std::string name;
    if (absl::StartsWith(host, "[")) {
      const size_t close = host.find(']');
      if (close == absl::string_view::npos) return false;
      name = std::string(host.substr(1, close - 1));
    } else {
      name = std::string(host.substr(0, host.find(':')));
    }
    return IsLoopbackHost(absl::AsciiStrToLower(name));
  }
  const HttpRoute route_;
  const bool loopback_only_;
};

MetricsEndpoint::~MetricsEndpoint() = default;

std::vector<int> MetricsEndpoint::ListeningPorts() const { return server_->getListeningPorts(); }

absl::StatusOr<std::unique_ptr<MetricsEndpoint>> ServeMetrics(
    const std::string& listen, std::vector<std::shared_ptr<prometheus::Collectable>> collectables,
    std::vector<HttpRoute> routes) {
  std::unique_ptr<MetricsEndpoint> endpoint(new MetricsEndpoint());
  endpoint->handler_ = std::make_unique<MetricsEndpoint::Handler>(std::move(collectables));
  std::string listen_host;
  int listen_port = 0;
  const bool loopback_only =
      SplitHostPort(listen, &listen_host, &listen_port).ok() && IsLoopbackHost(listen_host);
  for (HttpRoute& route : routes) {
    endpoint->route_handlers_.push_back(
        std::make_unique<MetricsEndpoint::RouteHandler>(std::move(route), loopback_only));
  }
  try {
    endpoint->server_ = std::make_unique<CivetServer>(
        std::vector<std::string>{"listening_ports", listen, "num_threads",
                                 std::to_string(kHttpThreads), "request_timeout_ms", "10000"});
  } catch (const std::exception& e) {
    return absl::UnavailableError(absl::StrCat("cannot serve metrics on ", listen, ": ", e.what()));
  }
  endpoint->server_->addHandler("/metrics", endpoint->handler_.get());
  for (size_t i = 0; i < endpoint->route_handlers_.size(); ++i) {
    // The handler keeps its route; the path was moved into it.
    endpoint->server_->addHandler(endpoint->route_handlers_[i]->path(),
                                  endpoint->route_handlers_[i].get());
  }
  return endpoint;
}

}  // namespace shipctl
