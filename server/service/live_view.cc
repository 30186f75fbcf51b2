#include "server/service/live_view.h"

#include <cmath>
#include <cstdint>
#include <utility>

#include "absl/status/status.h"
#include "absl/strings/ascii.h"
#include "absl/strings/match.h"
#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "absl/strings/str_split.h"
#include "absl/strings/strip.h"

#include "shipctl/v1/controller.pb.h"

namespace shipctl {

// The page's bytes, from server/web/live.html (server/web/embed_file.cmake).
extern const char kLiveHtml[];
extern const size_t kLiveHtmlSize;

absl::string_view LiveViewPage() { return absl::string_view(kLiveHtml, kLiveHtmlSize); }

namespace {

constexpr absl::string_view kSessionsPath = "/api/sessions";

// A JSON number; null for NaN and infinities, which JSON has not.
std::string Number(double value) {
  if (!std::isfinite(value)) return "null";
  return absl::StrFormat("%.10g", value);
}

HttpResponse Json(int status, std::string body) {
  HttpResponse response;
  response.status = status;
  response.content_type = "application/json";
  response.body = std::move(body);
  // Session data: never kept by a cache on the way.
  response.headers.emplace_back("Cache-Control", "no-store");
  response.headers.emplace_back("X-Content-Type-Options", "nosniff");
  return response;
}

HttpResponse Error(int status, absl::string_view message) {
  HttpResponse response = Json(status, absl::StrCat("{\"error\": ", JsonString(message), "}"));
  if (status == 401) response.headers.emplace_back("WWW-Authenticate", "Bearer");
  return response;
}

HttpResponse ErrorFor(const absl::Status& status) {
  switch (status.code()) {
    case absl::StatusCode::kUnauthenticated:
      return Error(401, status.message());
    case absl::StatusCode::kPermissionDenied:
      return Error(403, status.message());
    case absl::StatusCode::kNotFound:
      return Error(404, status.message());
    case absl::StatusCode::kInvalidArgument:
      return Error(400, status.message());
    case absl::StatusCode::kUnavailable:
    case absl::StatusCode::kAborted:           // a takeover raced the read: retry
    case absl::StatusCode::kDeadlineExceeded:  // the store did not answer in time
      return Error(503, status.message());
    default:
      return Error(500, status.message());
  }
}

// An enum value's name without its prefix, lowercase: "CONTROLLER_KIND_MPC" -> "mpc".
std::string EnumWord(const std::string& name, absl::string_view prefix) {
  return absl::AsciiStrToLower(absl::StripPrefix(name, prefix));
}

// "mpc/ltv", "mpc/paper", "los_pid" (the effective config has no UNSPECIFIED).
std::string ControllerName(const v1::ControllerConfig& config) {
  if (config.kind() == v1::CONTROLLER_KIND_LOS_PID) return "los_pid";
  const v1::LinearizationMode mode =
      config.mpc().linearization() == v1::LINEARIZATION_MODE_UNSPECIFIED
          ? v1::LINEARIZATION_MODE_LTV
          : config.mpc().linearization();
  return absl::StrCat("mpc/", EnumWord(v1::LinearizationMode_Name(mode), "LINEARIZATION_MODE_"));
}

std::string ObserverName(const v1::ControllerConfig& config) {
  const v1::ObserverKind kind = config.observer() == v1::OBSERVER_KIND_UNSPECIFIED
                                    ? v1::OBSERVER_KIND_DIRECT
                                    : config.observer();
  return EnumWord(v1::ObserverKind_Name(kind), "OBSERVER_KIND_");
}

void AppendSession(const v1::SessionInfo& info, std::string* out) {
  absl::StrAppend(out, "{\"session_id\": ", JsonString(info.session_id()),
                  ", \"label\": ", JsonString(info.label()),
                  ", \"principal\": ", JsonString(info.owner()),
                  ", \"controller\": ", JsonString(ControllerName(info.effective_config())),
                  ", \"observer\": ", JsonString(ObserverName(info.effective_config())),
                  ", \"steps\": ", info.steps(), ", \"last_seq\": ", info.last_seq(),
                  ", \"last_t_s\": ", Number(info.last_t_s()),
                  ", \"created_unix_s\": ", Number(info.created_unix_s()),
                  ", \"last_active_unix_s\": ", Number(info.last_active_unix_s()), "}");
}

void AppendStep(const StepRecord& r, std::string* out) {
  absl::StrAppend(out, "{\"seq\": ", r.seq, ", \"t_s\": ", Number(r.t_s),
                  ", \"pose_missing\": ", r.pose_missing ? "true" : "false",
                  ", \"pose_rejected\": ", r.pose_rejected ? "true" : "false",
                  ", \"fallback\": ", r.fallback ? "true" : "false");
  absl::StrAppend(out, ", \"x_m\": ", Number(r.x_m), ", \"y_m\": ", Number(r.y_m),
                  ", \"psi_rad\": ", Number(r.psi_rad), ", \"ref_x_m\": ", Number(r.ref_x_m),
                  ", \"ref_y_m\": ", Number(r.ref_y_m),
                  ", \"ref_psi_rad\": ", Number(r.ref_psi_rad));
  absl::StrAppend(
      out, ", \"surge_n\": ", Number(r.surge_n), ", \"yaw_nm\": ", Number(r.yaw_nm),
      ", \"surge_min_n\": ", Number(r.surge_min_n), ", \"surge_max_n\": ", Number(r.surge_max_n),
      ", \"yaw_min_nm\": ", Number(r.yaw_min_nm), ", \"yaw_max_nm\": ", Number(r.yaw_max_nm));
  absl::StrAppend(out, ", \"d_hat_surge_n\": ", Number(r.d_hat_surge_n),
                  ", \"d_hat_yaw_nm\": ", Number(r.d_hat_yaw_nm), ", \"u_mps\": ", Number(r.u_mps),
                  ", \"v_mps\": ", Number(r.v_mps), ", \"r_radps\": ", Number(r.r_radps),
                  ", \"tracking_error_m\": ", Number(r.tracking_error_m),
                  ", \"compute_time_us\": ", Number(r.compute_time_us), "}");
}

// The value of `name` in a query string ("a=1&b=2"), if present.
bool QueryValue(absl::string_view query, absl::string_view name, std::string* value) {
  for (absl::string_view part : absl::StrSplit(query, '&', absl::SkipEmpty())) {
    std::pair<absl::string_view, absl::string_view> kv =
        absl::StrSplit(part, absl::MaxSplits('=', 1));
    if (kv.first == name) {
      *value = std::string(kv.second);
      return true;
    }
  }
  return false;
}

}  // namespace

std::string JsonString(absl::string_view text) {
  std::string out = "\"";
  for (const char c : text) {
    const unsigned char u = static_cast<unsigned char>(c);
    switch (c) {
      case '"':
        out += "\\\"";
        break;
      case '\\':
        out += "\\\\";
        break;
      case '\n':
        out += "\\n";
        break;
      default:
        if (u < 0x20 || c == '<' || u == 0x7f) {
          absl::StrAppendFormat(&out, "\\u%04x", u);
        } else {
          out += c;  // UTF-8 passes through (protobuf strings are valid UTF-8)
        }
    }
  }
  out += "\"";
  return out;
}

LiveView::LiveView(SessionManager* sessions, std::shared_ptr<const Authenticator> authenticator)
    : sessions_(sessions), authenticator_(std::move(authenticator)) {}

std::vector<HttpRoute> LiveView::Routes() const {
  return {{"/live", [this](const HttpRequest&) { return Page(); }},
          {"/api", [this](const HttpRequest& request) { return Api(request); }}};
}

HttpResponse LiveView::Page() const {
  HttpResponse response;
  response.content_type = "text/html; charset=utf-8";
  response.body = std::string(LiveViewPage());
  // The page loads nothing from anywhere (it works offline) and talks only
  // to this server; it is never framed, and sends no Referer.
  response.headers.emplace_back(
      "Content-Security-Policy",
      "default-src 'none'; script-src 'unsafe-inline'; style-src 'unsafe-inline'; "
      "connect-src 'self'; img-src 'self' data:; frame-ancestors 'none'");
  response.headers.emplace_back("X-Content-Type-Options", "nosniff");
  response.headers.emplace_back("Referrer-Policy", "no-referrer");
  return response;
}

HttpResponse LiveView::Api(const HttpRequest& request) const {
  Caller caller;
  if (authenticator_ != nullptr) {
    if (request.authorization.empty() && authenticator_->requires_token()) {
      return Error(401, "missing 'Authorization: Bearer <token>' header");
    }
    std::vector<absl::string_view> authorization(request.authorization.begin(),
                                                 request.authorization.end());
    absl::StatusOr<Caller> authenticated = authenticator_->Authenticate(authorization, "");
    if (!authenticated.ok()) return ErrorFor(authenticated.status());
    caller = *std::move(authenticated);
  }
  absl::string_view path = request.path;
  if (path == kSessionsPath || path == absl::StrCat(kSessionsPath, "/")) {
    std::string body = "{\"sessions\": [";
    bool first = true;
    for (const v1::SessionInfo& info : sessions_->List(&caller)) {
      if (!first) body += ", ";
      first = false;
      AppendSession(info, &body);
    }
    body += "]}";
    return Json(200, std::move(body));
  }
  // /api/sessions/<id>/steps
  if (!absl::ConsumePrefix(&path, kSessionsPath) || !absl::ConsumePrefix(&path, "/") ||
      !absl::ConsumeSuffix(&path, "/steps") || path.empty() || absl::StrContains(path, '/')) {
    return Error(404, absl::StrCat("no such path: ", request.path,
                                   " (the API has /api/sessions and "
                                   "/api/sessions/<id>/steps?since=<seq>)"));
  }
  const std::string session_id(path);
  uint64_t since = 0;
  std::string since_text;
  const bool has_since = QueryValue(request.query, "since", &since_text);
  if (has_since && (since_text.empty() || !absl::ascii_isdigit(since_text[0]) ||
                    !absl::SimpleAtoi(since_text, &since))) {
    return Error(400,
                 "since must be a step seq: a non-negative integer (omit it for every "
                 "kept step)");
  }
  absl::StatusOr<StepHistory::Page> page =
      sessions_->RecentSteps(session_id, since, /*all=*/!has_since, &caller);
  if (!page.ok()) return ErrorFor(page.status());
  std::string body =
      absl::StrCat("{\"session_id\": ", JsonString(session_id), ", \"capacity\": ", page->capacity,
                   ", \"recorded\": ", page->recorded, ", \"steps\": [");
  for (size_t i = 0; i < page->steps.size(); ++i) {
    if (i > 0) body += ", ";
    AppendStep(page->steps[i], &body);
  }
  body += "]}";
  return Json(200, std::move(body));
}

}  // namespace shipctl
