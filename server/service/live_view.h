// The live view: a web page and its JSON API, served on the metrics
// endpoint's listener (--metrics_listen) beside /metrics:
//
//   GET /live                               the page (server/web/live.html, built
//                                           into the binary; no external assets)
//   GET /api/sessions                       the sessions the caller may see
//   GET /api/sessions/<id>/steps[?since=S]  the session's kept recent steps
//                                           (step_history.h) with seq > S
//
// With a token table (--tokens_file) the /api paths need
// "Authorization: Bearer <token>" (401 without a known one) and show each
// caller what ListSessions / GetSession would: an admin every session, anyone
// else its own; another principal's session answers 404 exactly as an
// unknown id does. Without authentication they are open, like /metrics. With
// client-certificate identity alone (mTLS without tokens) they answer 401:
// plain HTTP carries no certificate. The page itself holds no data and is
// always served. docs/live_view.md is the contract.
#ifndef SHIPCTL_SERVER_SERVICE_LIVE_VIEW_H_
#define SHIPCTL_SERVER_SERVICE_LIVE_VIEW_H_

#include <memory>
#include <string>
#include <vector>

#include "absl/strings/string_view.h"

#include "server/service/auth.h"
#include "server/service/metrics.h"
#include "server/service/session_manager.h"

namespace shipctl {

// The page, server/web/live.html (generated at build time).
absl::string_view LiveViewPage();

// Thread-safe; `sessions` and `authenticator` must outlive it.
class LiveView {
 public:
  // `authenticator` null: every caller is the anonymous principal.
  LiveView(SessionManager* sessions, std::shared_ptr<const Authenticator> authenticator);

  // /live and /api, for ServeMetrics.
  std::vector<HttpRoute> Routes() const;

  HttpResponse Page() const;
  // A GET under /api. 400 for a `since` that is not a non-negative integer,
  // 401 without a valid token (when tokens are required), 404 for an unknown
  // path or a session the caller may not see, 503 when the session store
  // does not answer. Error bodies are {"error": "..."} and never quote a token.
  HttpResponse Api(const HttpRequest& request) const;

 private:
  SessionManager* const sessions_;
  const std::shared_ptr<const Authenticator> authenticator_;
};

// `text` as a JSON string literal, quotes included ('<' escaped as well, so
// that it may sit inside HTML).
std::string JsonString(absl::string_view text);

}  // namespace shipctl

#endif  // SHIPCTL_SERVER_SERVICE_LIVE_VIEW_H_
