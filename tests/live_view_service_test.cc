// The live view's HTTP endpoints (live_view.h) on a real ShipServer's metrics
// listener (127.0.0.1, port 0): the token check and session ownership with
// their exact status codes, the steps' content against the replies, the
// ring's bound, `since`, and readers polling while sessions step.
#include <atomic>
#include <cmath>
#include <cstdint>
#include <memory>
#include <optional>
#include <string>
#include <thread>
#include <utility>
#include <vector>

#include "absl/strings/match.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_replace.h"
#include "gtest/gtest.h"

#include "server/service/auth.h"
#include "server/service/live_view.h"
#include "server/service/ship_server.h"
#include "server/service/step_history.h"
#include "shipctl/v1/control_service.pb.h"
#include "tests/testing/http_get.h"
#include "tests/testing/json.h"
#include "tests/testing/redis_server.h"
#include "tests/testing/requests.h"

namespace shipctl {
namespace {

using test_support::HttpGet;
using test_support::HttpResult;

constexpr char kAliceToken[] = "alice-token-0123456789";
constexpr char kBobToken[] = "bob-token-0123456789ab";
constexpr char kAdminToken[] = "admin-token-0123456789";

std::shared_ptr<const Authenticator> Tokens() {
  absl::StatusOr<TokenTable> table = TokenTable::Parse(
      absl::StrCat(kAliceToken, " alice\n", kBobToken, " bob\n", kAdminToken, " ops admin\n"),
      "tokens");
  EXPECT_TRUE(table.ok()) << table.status();
  AuthenticatorOptions options;
  options.tokens = std::make_shared<const TokenTable>(*std::move(table));
  return std::make_shared<const Authenticator>(options);
}

std::vector<std::pair<std::string, std::string>> Bearer(const std::string& token) {
  return {{"Authorization", absl::StrCat("Bearer ", token)}};
}

using test_support::Json;

Json ParseJson(const std::string& body) {
  std::optional<Json> parsed = Json::Parse(body);
  EXPECT_TRUE(parsed.has_value()) << body;
  return parsed.value_or(Json());
}

const std::vector<Json>& Field(const Json& object, const std::string& key) {
  return object[key].array;
}

double Number(const Json& object, const std::string& key) { return object[key].number; }

class LiveViewTest : public ::testing::Test {
 protected:
  void Start(std::shared_ptr<const Authenticator> auth, int step_history = 600) {
    ShipServerOptions options;
    options.listen = "127.0.0.1:0";
    options.metrics_listen = "127.0.0.1:0";
    options.authenticator = std::move(auth);
    options.step_history = step_history;
    absl::StatusOr<std::unique_ptr<ShipServer>> server = ShipServer::Start(options);
    ASSERT_TRUE(server.ok()) << server.status();
    server_ = *std::move(server);
    http_ = server_->metrics_address();
  }
  void TearDown() override {
    if (server_ != nullptr) server_->Shutdown(absl::ZeroDuration());
  }

  std::string Create(const std::string& owner, const std::string& label = "line") {
    absl::StatusOr<v1::CreateSessionResponse> created =
        server_->sessions().Create(test_support::StraightLineCreate(label), owner);
    EXPECT_TRUE(created.ok()) << created.status();
    return created.ok() ? created->session_id() : "";
  }
  v1::StepReply Step(const std::string& id, uint64_t k) {
    test_support::LineStep at;
    at.y_m = 2;  // off the line: a tracking error to see
    absl::StatusOr<v1::StepReply> reply =
        server_->sessions().Step(test_support::StepOnLine(id, k, at));
    EXPECT_TRUE(reply.ok()) << reply.status();
    return reply.ok() ? *reply : v1::StepReply();
  }
  static std::string StepsPath(const std::string& id, const std::string& query = "") {
    return absl::StrCat("/api/sessions/", id, "/steps", query);
  }

  std::unique_ptr<ShipServer> server_;
  std::string http_;
};

TEST_F(LiveViewTest, WithTokensTheApiNeedsOneAndNeverEchoesIt) {
  Start(Tokens());
  const std::string id = Create("alice");
  for (const std::string& path : {std::string("/api/sessions"), StepsPath(id)}) {
    const HttpResult none = HttpGet(http_, path);
    EXPECT_EQ(none.status, 401) << path << "\n" << none.raw;
    EXPECT_TRUE(absl::StrContains(none.headers, "WWW-Authenticate: Bearer")) << none.raw;
    EXPECT_TRUE(absl::StrContains(none.body, "Authorization: Bearer")) << none.body;
    const std::string wrong = "not-a-token-but-long-enough";
    const HttpResult bad = HttpGet(http_, path, Bearer(wrong));
    EXPECT_EQ(bad.status, 401) << bad.raw;
    EXPECT_FALSE(absl::StrContains(bad.raw, wrong)) << bad.raw;
    const HttpResult basic = HttpGet(http_, path, {{"Authorization", "Basic YWxpY2U6eA=="}});
    EXPECT_EQ(basic.status, 401) << basic.raw;
  }
  EXPECT_EQ(HttpGet(http_, "/api/sessions", Bearer(kAliceToken)).status, 200);
  // The page holds no data: served without a token. So is /metrics
  // (server-wide counts only; docs/live_view.md says why).
  const HttpResult page = HttpGet(http_, "/live");
  EXPECT_EQ(page.status, 200);
  EXPECT_TRUE(absl::StrContains(page.headers, "Content-Type: text/html")) << page.headers;
  EXPECT_TRUE(absl::StrContains(page.headers, "Content-Security-Policy: default-src 'none'"))
      << page.headers;
  EXPECT_EQ(page.body, std::string(LiveViewPage()));
  EXPECT_TRUE(absl::StrContains(page.body, "data-last-seq")) << "the test hook is gone";
  EXPECT_EQ(HttpGet(http_, "/metrics").status, 200);
}

TEST_F(LiveViewTest, EachCallerSeesWhatListSessionsWouldShowIt) {
  Start(Tokens());
  const std::string alices = Create("alice", "alice's");
  const std::string bobs = Create("bob", "bob's");
  Step(alices, 0);
  Step(bobs, 0);

  const auto listed = [&](const char* token) {
    std::vector<std::string> ids;
    const HttpResult r = HttpGet(http_, "/api/sessions", Bearer(token));
    EXPECT_EQ(r.status, 200) << r.raw;
    const Json parsed = ParseJson(r.body);
    for (const auto& s : Field(parsed, "sessions")) {
      ids.push_back(s["session_id"].string);
    }
    return ids;
  };
  EXPECT_EQ(listed(kAliceToken), std::vector<std::string>{alices});
  EXPECT_EQ(listed(kBobToken), std::vector<std::string>{bobs});
  EXPECT_EQ(listed(kAdminToken), (std::vector<std::string>{alices, bobs}));

  // Another principal's session answers exactly as an unknown id.
  const HttpResult foreign = HttpGet(http_, StepsPath(bobs), Bearer(kAliceToken));
  EXPECT_EQ(foreign.status, 404) << foreign.raw;
  const std::string unknown_id(32, 'a');
  const HttpResult unknown = HttpGet(http_, StepsPath(unknown_id), Bearer(kAliceToken));
  EXPECT_EQ(unknown.status, 404) << unknown.raw;
  EXPECT_EQ(absl::StrReplaceAll(foreign.body, {{bobs, unknown_id}}), unknown.body);
  EXPECT_EQ(HttpGet(http_, StepsPath(alices), Bearer(kAliceToken)).status, 200);
  EXPECT_EQ(HttpGet(http_, StepsPath(bobs), Bearer(kAdminToken)).status, 200);

  // A listed session's fields.
  const HttpResult mine = HttpGet(http_, "/api/sessions", Bearer(kAliceToken));
  const Json mine_parsed = ParseJson(mine.body);
  const Json& s = Field(mine_parsed, "sessions")[0];
  EXPECT_EQ(s["label"].string, "alice's");
  EXPECT_EQ(s["principal"].string, "alice");
  EXPECT_EQ(s["controller"].string, "mpc/ltv");
  EXPECT_EQ(s["observer"].string, "direct");
  EXPECT_EQ(s["steps"].number, 1);
}

TEST_F(LiveViewTest, BadPathsSinceAndMethodsHaveTheirCodes) {
  Start(nullptr);
  const std::string id = Create("");
  Step(id, 0);
  for (const char* since : {"?since=-1", "?since=abc", "?since=", "?since=1.5", "?since=+3",
                            "?since=99999999999999999999999"}) {
    const HttpResult r = HttpGet(http_, StepsPath(id, since));
    EXPECT_EQ(r.status, 400) << since << "\n" << r.raw;
    EXPECT_TRUE(absl::StrContains(r.body, "since must be a step seq")) << r.body;
  }
  EXPECT_EQ(HttpGet(http_, StepsPath(id, "?since=0")).status, 200);
  EXPECT_EQ(HttpGet(http_, "/api/nothing").status, 404);
  EXPECT_EQ(HttpGet(http_, absl::StrCat("/api/sessions/", id)).status, 404);
  EXPECT_EQ(HttpGet(http_, absl::StrCat("/api/sessions/", id, "/steps/x")).status, 404);
  EXPECT_EQ(HttpGet(http_, "/api/sessions//steps").status, 404);
  EXPECT_EQ(test_support::HttpRequestTo(http_, "POST", "/api/sessions").status, 405);
  EXPECT_EQ(test_support::HttpRequestTo(http_, "DELETE", StepsPath(id)).status, 405);
  // Without tokens the API is open, like /metrics.
  EXPECT_EQ(HttpGet(http_, "/api/sessions").status, 200);
}

// DNS rebinding: on a loopback listener the page and the API answer only a
// loopback Host; /metrics (servers scrape it, not browsers) answers any.
TEST_F(LiveViewTest, ALoopbackListenerServesTheViewToLoopbackHostNamesOnly) {
  Start(nullptr);
  const std::string port = http_.substr(http_.rfind(':') + 1);
  for (const std::string& host : {"localhost:" + port, "127.0.0.1:" + port, "[::1]:" + port,
                                 std::string("LOCALHOST")}) {
    EXPECT_EQ(HttpGet(http_, "/api/sessions", {{"Host", host}}).status, 200) << host;
    EXPECT_EQ(HttpGet(http_, "/live", {{"Host", host}}).status, 200) << host;
  }
  for (const std::string& host : {"attacker.example:" + port, std::string("attacker.example"),
                                 std::string("127.0.0.1.attacker.example"), "[::2]:" + port}) {
    const HttpResult api = HttpGet(http_, "/api/sessions", {{"Host", host}});
    EXPECT_EQ(api.status, 403) << host;
    EXPECT_TRUE(absl::StrContains(api.body, "use a loopback host name")) << api.body;
    EXPECT_EQ(HttpGet(http_, "/live", {{"Host", host}}).status, 403) << host;
    EXPECT_EQ(HttpGet(http_, "/metrics", {{"Host", host}}).status, 200) << host;
  }
}

TEST_F(LiveViewTest, StepsCarryWhatTheRepliesSaidAndSinceSkipsTheSeen) {
  Start(nullptr);
  const std::string id = Create("");
  std::vector<v1::StepReply> replies;
  for (uint64_t k = 0; k < 5; ++k) replies.push_back(Step(id, k));
  // A replay (the same seq again) is no new step.
  Step(id, 4);

  const HttpResult all = HttpGet(http_, StepsPath(id));
  ASSERT_EQ(all.status, 200) << all.raw;
  EXPECT_TRUE(absl::StrContains(all.headers, "Cache-Control: no-store")) << all.headers;
  const Json page = ParseJson(all.body);
  EXPECT_EQ(page["capacity"].number, 600);
  EXPECT_EQ(page["recorded"].number, 5);
  const auto& steps = Field(page, "steps");
  ASSERT_EQ(steps.size(), 5u);
  const v1::InputBounds bounds = server_->sessions().Get(id)->effective_config().bounds();
  for (int k = 0; k < 5; ++k) {
    const Json& s = steps[k];
    const v1::StepReply& reply = replies[k];
    const v1::StepRequest request = test_support::StepOnLine(id, k, {.y_m = 2});
    EXPECT_EQ(Number(s, "seq"), k);
    EXPECT_DOUBLE_EQ(Number(s, "t_s"), request.t_s());
    EXPECT_NEAR(Number(s, "x_m"), request.pose().x_m(), 1e-9);
    EXPECT_NEAR(Number(s, "y_m"), 2, 1e-9);
    EXPECT_NEAR(Number(s, "ref_x_m"), reply.reference().x_m(), 1e-6);
    EXPECT_NEAR(Number(s, "ref_y_m"), reply.reference().y_m(), 1e-6);
    EXPECT_NEAR(Number(s, "surge_n"), reply.applied().surge_n(), 1e-3);
    EXPECT_NEAR(Number(s, "yaw_nm"), reply.applied().yaw_nm(), 1e-3);
    EXPECT_NEAR(Number(s, "d_hat_surge_n"), reply.d_hat().surge_n(), 1e-3);
    EXPECT_NEAR(Number(s, "d_hat_yaw_nm"), reply.d_hat().yaw_nm(), 1e-3);
    EXPECT_NEAR(Number(s, "u_mps"), reply.nu_hat().u_mps(), 1e-8);
    EXPECT_EQ(Number(s, "surge_min_n"), bounds.min().surge_n());
    EXPECT_EQ(Number(s, "surge_max_n"), bounds.max().surge_n());
    EXPECT_EQ(Number(s, "yaw_min_nm"), bounds.min().yaw_nm());
    EXPECT_EQ(Number(s, "yaw_max_nm"), bounds.max().yaw_nm());
    EXPECT_LE(Number(s, "surge_min_n"), Number(s, "surge_n"));
    EXPECT_GE(Number(s, "surge_max_n"), Number(s, "surge_n"));
    EXPECT_NEAR(
        Number(s, "tracking_error_m"),
        std::hypot(request.pose().x_m() - reply.reference().x_m(), 2 - reply.reference().y_m()),
        1e-6);
  }

  const HttpResult after = HttpGet(http_, StepsPath(id, "?since=2"));
  ASSERT_EQ(after.status, 200);
  const Json after_parsed = ParseJson(after.body);
  const auto& later = Field(after_parsed, "steps");
  ASSERT_EQ(later.size(), 2u);
  EXPECT_EQ(Number(later[0], "seq"), 3);
  EXPECT_EQ(Number(later[1], "seq"), 4);
  EXPECT_EQ(Field(ParseJson(HttpGet(http_, StepsPath(id, "?since=4")).body), "steps").size(), 0);

  // A missing pose is null, not a number.
  v1::StepRequest missing = test_support::StepOnLine(id, 5);
  missing.set_pose_missing(true);
  ASSERT_TRUE(server_->sessions().Step(missing).ok());
  const HttpResult last = HttpGet(http_, StepsPath(id, "?since=4"));
  EXPECT_TRUE(absl::StrContains(last.body,
                                "\"pose_missing\": true, \"pose_rejected\": false, "
                                "\"fallback\": false, \"x_m\": null"))
      << last.body;
}

TEST_F(LiveViewTest, TheRingKeepsTheLastStepsAndIsChargedToTheMemoryBudget) {
  Start(nullptr, /*step_history=*/8);
  const std::string id = Create("");
  for (uint64_t k = 0; k < 20; ++k) Step(id, k);
  const Json page = ParseJson(HttpGet(http_, StepsPath(id)).body);
  EXPECT_EQ(page["capacity"].number, 8);
  EXPECT_EQ(page["recorded"].number, 20);
  const auto& steps = Field(page, "steps");
  ASSERT_EQ(steps.size(), 8u);
  for (int i = 0; i < 8; ++i) EXPECT_EQ(Number(steps[i], "seq"), 12 + i);
  // since older than the ring: what is kept.
  EXPECT_EQ(Field(ParseJson(HttpGet(http_, StepsPath(id, "?since=3")).body), "steps").size(), 8);

  // The charge: the same session on a server without history costs
  // exactly StepHistory::BytesFor(8) less.
  const size_t with_history = server_->sessions().charged_memory_bytes();
  server_->Shutdown(absl::ZeroDuration());
  server_.reset();
  Start(nullptr, /*step_history=*/0);
  const std::string plain = Create("");
  Step(plain, 0);
  EXPECT_EQ(with_history - server_->sessions().charged_memory_bytes(), StepHistory::BytesFor(8));
  const Json none = ParseJson(HttpGet(http_, StepsPath(plain)).body);
  EXPECT_EQ(none["capacity"].number, 0);
  EXPECT_EQ(Field(none, "steps").size(), 0u);
}

// Readers poll with since= while every session steps on its own thread: each
// poll returns only new seqs, in order, and the ring ends holding the last ones.
TEST_F(LiveViewTest, PollingWhileSessionsStepSeesEveryKeptStepInOrder) {
  constexpr int kSessions = 3;
  constexpr uint64_t kSteps = 150;
  constexpr int kHistory = 64;
  Start(Tokens(), kHistory);
  std::vector<std::string> ids;
  for (int i = 0; i < kSessions; ++i) ids.push_back(Create("alice"));
  std::atomic<int> stepping{kSessions};
  std::vector<std::thread> threads;
  for (const std::string& id : ids) {
    threads.emplace_back([&, id] {
      for (uint64_t k = 0; k < kSteps; ++k) Step(id, k);
      --stepping;
    });
  }
  std::atomic<int> polls{0};
  std::atomic<int> failures{0};
  for (const std::string& id : ids) {
    threads.emplace_back([&, id] {
      int64_t last = -1;
      while (true) {
        const bool done = stepping.load() == 0;
        const std::string query = last < 0 ? "" : absl::StrCat("?since=", last);
        const HttpResult r = HttpGet(http_, StepsPath(id, query), Bearer(kAliceToken));
        if (r.status != 200) {
          ++failures;
          return;
        }
        ++polls;
        const Json parsed = ParseJson(r.body);
        for (const auto& s : Field(parsed, "steps")) {
          const int64_t seq = static_cast<int64_t>(Number(s, "seq"));
          if (seq <= last) ++failures;  // since= must return only newer steps, in order
          last = seq;
        }
        if (done) break;
      }
      if (last != static_cast<int64_t>(kSteps) - 1) ++failures;
    });
  }
  for (std::thread& t : threads) t.join();
  EXPECT_EQ(failures.load(), 0);
  EXPECT_GE(polls.load(), kSessions);
  for (const std::string& id : ids) {
    const Json parsed = ParseJson(HttpGet(http_, StepsPath(id), Bearer(kAliceToken)).body);
    const auto& steps = Field(parsed, "steps");
    ASSERT_EQ(steps.size(), static_cast<size_t>(kHistory));
    EXPECT_EQ(Number(steps[0], "seq"), kSteps - kHistory);
    EXPECT_EQ(Number(steps[kHistory - 1], "seq"), kSteps - 1);
  }
}

// With a shared session store the list is the cluster's, and the history is
// the replica's that steps the session: another replica answers with none
// (capacity 0) until it takes the session over, then with what it stepped.
class LiveViewStoreTest : public test_support::RedisTest {
 protected:
  std::unique_ptr<ShipServer> Start(const std::string& replica) {
    ShipServerOptions options;
    options.listen = "127.0.0.1:0";
    options.metrics_listen = "127.0.0.1:0";
    options.session_store = redis().url();
    options.replica_id = replica;
    absl::StatusOr<std::unique_ptr<ShipServer>> server = ShipServer::Start(options);
    EXPECT_TRUE(server.ok()) << server.status();
    return server.ok() ? *std::move(server) : nullptr;
  }
};

TEST_F(LiveViewStoreTest, TheHistoryIsTheSteppingReplicas) {
  std::unique_ptr<ShipServer> a = Start("a");
  std::unique_ptr<ShipServer> b = Start("b");
  ASSERT_TRUE(a && b);
  absl::StatusOr<v1::CreateSessionResponse> created =
      a->sessions().Create(test_support::StraightLineCreate("shared"));
  ASSERT_TRUE(created.ok()) << created.status();
  const std::string id = created->session_id();
  for (uint64_t k = 0; k < 3; ++k) {
    ASSERT_TRUE(a->sessions().Step(test_support::StepOnLine(id, k)).ok());
  }
  const std::string steps = absl::StrCat("/api/sessions/", id, "/steps");

  const Json listed_on_b = ParseJson(HttpGet(b->metrics_address(), "/api/sessions").body);
  ASSERT_EQ(Field(listed_on_b, "sessions").size(), 1u);
  EXPECT_EQ(Field(listed_on_b, "sessions")[0]["session_id"].string, id);
  EXPECT_EQ(Field(listed_on_b, "sessions")[0]["steps"].number, 3);

  const Json on_a = ParseJson(HttpGet(a->metrics_address(), steps).body);
  EXPECT_EQ(on_a["capacity"].number, 600);
  EXPECT_EQ(Field(on_a, "steps").size(), 3u);
  const HttpResult b_before = HttpGet(b->metrics_address(), steps);
  ASSERT_EQ(b_before.status, 200) << b_before.raw;
  const Json on_b = ParseJson(b_before.body);
  EXPECT_EQ(on_b["capacity"].number, 0);
  EXPECT_EQ(Field(on_b, "steps").size(), 0u);
  EXPECT_EQ(
      HttpGet(b->metrics_address(), absl::StrCat("/api/sessions/", std::string(32, 'b'), "/steps"))
          .status,
      404);

  // B takes the session over at its next step: its history starts there.
  ASSERT_TRUE(b->sessions().Step(test_support::StepOnLine(id, 3)).ok());
  const Json taken = ParseJson(HttpGet(b->metrics_address(), steps).body);
  EXPECT_EQ(taken["capacity"].number, 600);
  EXPECT_EQ(taken["recorded"].number, 1);
  ASSERT_EQ(Field(taken, "steps").size(), 1u);
  EXPECT_EQ(Number(Field(taken, "steps")[0], "seq"), 3);
  b->Shutdown(absl::ZeroDuration());
  a->Shutdown(absl::ZeroDuration());
}

TEST(LiveViewJsonTest, StringsAreEscapedForJsonAndHtml) {
  EXPECT_EQ(JsonString("a\"b\\c\nd\x01<"), "\"a\\\"b\\\\c\\nd\\u0001\\u003c\"");
  EXPECT_EQ(JsonString("ü"), "\"ü\"");
}

TEST(LiveViewOptionsTest, StepHistoryOutOfRangeIsRefused) {
  ShipServerOptions options;
  options.listen = "127.0.0.1:0";
  options.step_history = -1;
  EXPECT_EQ(ShipServer::Start(options).status().code(), absl::StatusCode::kInvalidArgument);
  options.step_history = ShipServerOptions::kMaxStepHistory + 1;
  EXPECT_EQ(ShipServer::Start(options).status().code(), absl::StatusCode::kInvalidArgument);
}

}  // namespace
}  // namespace shipctl
