// Per-principal quotas: the tokens file's sessions= / steps_per_s= and the
// flag defaults they override, the step-rate token bucket, and ship_server in
// process on 127.0.0.1 port 0 refusing one tenant over its quota
// (RESOURCE_EXHAUSTED, counted, nothing changed) while the others carry on.
// Also the client library riding out shedding: its Control stream and its
// unary Step retry a RESOURCE_EXHAUSTED that carries the server's retry hint;
// and the ship_server binary's quota flags.
#include <sys/wait.h>
#include <unistd.h>

#include <atomic>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <memory>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include "absl/strings/ascii.h"
#include "absl/strings/match.h"
#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_split.h"
#include "absl/time/clock.h"
#include "absl/time/time.h"
#include "gtest/gtest.h"
#include <grpcpp/grpcpp.h>

#include "client/ship_control_client.h"
#include "server/service/auth.h"
#include "server/service/quota.h"
#include "server/service/ship_server.h"
#include "shipctl/v1/control_service.grpc.pb.h"
#include "tests/testing/requests.h"

namespace shipctl {
namespace {

constexpr char kAliceToken[] = "alice-token-0123456789";
constexpr char kBobToken[] = "bob-token-0123456789ab";
constexpr char kOpsToken[] = "ops-token-0123456789abc";

using test_support::StraightLineCreate;

v1::StepRequest StepAt(const std::string& id, uint64_t k) {
  return test_support::StepOnLine(id, k, {.y_m = 0.3});
}

// ------------------------------------------------------------ tokens file

TEST(QuotaTokensTest, QuotasParseInAnyOrderAndOverrideTheDefaults) {
  absl::StatusOr<TokenTable> table = TokenTable::Parse(
      "alice-token-0123456789 alice sessions=2 steps_per_s=2.5\n"
      "alice-token-second-0123 alice steps_per_s=2.5\n"  // agrees
      "ops-token-0123456789abc ops sessions=0 admin\n"   // 0: explicitly no cap
      "bob-token-0123456789ab bob\n",
      "tokens.txt");
  ASSERT_TRUE(table.ok()) << table.status();
  EXPECT_EQ(table->size(), 4u);
  AuthenticatorOptions options;
  options.tokens = std::make_shared<const TokenTable>(*std::move(table));
  options.default_quota.max_sessions = 5;
  options.default_quota.max_steps_per_s = 100;
  const Authenticator auth(options);
  PrincipalQuota q = auth.QuotaFor("alice");
  EXPECT_EQ(q.max_sessions, 2);
  EXPECT_EQ(q.max_steps_per_s, 2.5);
  q = auth.QuotaFor("ops");
  EXPECT_EQ(q.max_sessions, 0);
  EXPECT_EQ(q.max_steps_per_s, 100);
  q = auth.QuotaFor("bob");
  EXPECT_EQ(q.max_sessions, 5);
  EXPECT_EQ(q.max_steps_per_s, 100);
  absl::StatusOr<Caller> ops = auth.Authenticate({"Bearer ops-token-0123456789abc"}, "");
  ASSERT_TRUE(ops.ok());
  EXPECT_TRUE(ops->admin);
}

TEST(QuotaTokensTest, BadOrConflictingQuotasNameTheLine) {
  for (const auto& [text, what] : std::vector<std::pair<std::string, std::string>>{
           {"alice-token-0123456789 alice sessions=-1\n", "sessions="},
           {"alice-token-0123456789 alice sessions=two\n", "sessions="},
           {"alice-token-0123456789 alice steps_per_s=nan\n", "steps_per_s="},
           {"alice-token-0123456789 alice steps_per_s=-3\n", "steps_per_s="},
           {"alice-token-0123456789 alice streams=3\n", "unknown option 'streams'"},
           {"alice-token-0123456789 alice sessions=2\nalice-token-second-0123 alice sessions=3\n",
            "tokens.txt:2: quota of principal 'alice' differs"},
       }) {
    absl::StatusOr<TokenTable> table = TokenTable::Parse(text, "tokens.txt");
    EXPECT_EQ(table.status().code(), absl::StatusCode::kInvalidArgument) << text;
    EXPECT_TRUE(absl::StrContains(table.status().message(), what)) << table.status();
    EXPECT_FALSE(absl::StrContains(table.status().message(), "alice-token")) << "token quoted";
  }
}

// ------------------------------------------------------------ token bucket

TEST(StepRateLimiterTest, OneSecondsWorthThenTheRateAndPrincipalsAreIndependent) {
  StepRateLimiter limiter;
  const absl::Time t0 = absl::FromUnixSeconds(1000);
  absl::Duration wait;
  for (int i = 0; i < 4; ++i) EXPECT_TRUE(limiter.TryAcquire("alice", 4, t0)) << i;
  EXPECT_FALSE(limiter.TryAcquire("alice", 4, t0, &wait));
  EXPECT_EQ(wait, absl::Milliseconds(250));
  EXPECT_TRUE(limiter.TryAcquire("bob", 4, t0)) << "another principal has its own bucket";
  EXPECT_TRUE(limiter.TryAcquire("alice", 4, t0 + absl::Milliseconds(250)));
  EXPECT_FALSE(limiter.TryAcquire("alice", 4, t0 + absl::Milliseconds(260)));
  // A slow rate still allows one step; a clock that steps back refills nothing.
  EXPECT_TRUE(limiter.TryAcquire("carol", 0.1, t0));
  EXPECT_FALSE(limiter.TryAcquire("carol", 0.1, t0 - absl::Seconds(60), &wait));
  EXPECT_EQ(wait, absl::Seconds(10));
  // No quota: always.
  for (int i = 0; i < 100; ++i) EXPECT_TRUE(limiter.TryAcquire("dave", 0, t0));
}

// ------------------------------------------------------------ the server

class QuotaServiceTest : public ::testing::Test {
 protected:
  void Start(const std::string& tokens, PrincipalQuota defaults = {}) {
    absl::StatusOr<TokenTable> table = TokenTable::Parse(tokens, "tokens");
    ASSERT_TRUE(table.ok()) << table.status();
    AuthenticatorOptions auth;
    auth.tokens = std::make_shared<const TokenTable>(*std::move(table));
    auth.default_quota = defaults;
    ShipServerOptions options;
    options.listen = "127.0.0.1:0";
    options.authenticator = std::make_shared<const Authenticator>(auth);
    // Time for the step buckets stands still unless a test moves it (call
    // deadlines are real time plus seconds, so they stay ahead of it).
    options.deadline_clock = [this] { return t0_ + absl::Milliseconds(offset_ms_.load()); };
    absl::StatusOr<std::unique_ptr<ShipServer>> server = ShipServer::Start(options);
    ASSERT_TRUE(server.ok()) << server.status();
    server_ = *std::move(server);
    channel_ = grpc::CreateChannel(server_->address(), grpc::InsecureChannelCredentials());
    stub_ = v1::ShipControl::NewStub(channel_);
  }

  std::unique_ptr<grpc::ClientContext> Ctx(const std::string& token) const {
    auto ctx = std::make_unique<grpc::ClientContext>();
    ctx->set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(20));
    ctx->AddMetadata("authorization", absl::StrCat("Bearer ", token));
    return ctx;
  }
  grpc::Status Create(const std::string& token, std::string* id = nullptr) {
    v1::CreateSessionResponse resp;
    grpc::Status s = stub_->CreateSession(Ctx(token).get(), StraightLineCreate(), &resp);
    if (id != nullptr) *id = resp.session_id();
    return s;
  }
  std::string MustCreate(const std::string& token) {
    std::string id;
    grpc::Status s = Create(token, &id);
    EXPECT_TRUE(s.ok()) << s.error_code() << " " << s.error_message();
    return id;
  }
  // A unary step; `retry_after` gets the trailer (or "" if none).
  grpc::Status Step(const std::string& token, const v1::StepRequest& req,
                    std::string* retry_after = nullptr) {
    std::unique_ptr<grpc::ClientContext> ctx = Ctx(token);
    v1::StepReply reply;
    grpc::Status s = stub_->Step(ctx.get(), req, &reply);
    if (retry_after != nullptr) {
      retry_after->clear();
      const auto& trailers = ctx->GetServerTrailingMetadata();
      auto it = trailers.find(kRetryAfterMetadata);
      if (it != trailers.end()) retry_after->assign(it->second.data(), it->second.size());
    }
    return s;
  }
  // One step on a new Control stream: its final status.
  grpc::Status StreamStep(const std::string& token, const v1::StepRequest& req) {
    std::unique_ptr<grpc::ClientContext> ctx = Ctx(token);
    auto stream = stub_->Control(ctx.get());
    stream->Write(req);
    stream->WritesDone();
    v1::StepReply reply;
    while (stream->Read(&reply)) {
    }
    return stream->Finish();
  }
  uint64_t Steps(const std::string& id) {
    absl::StatusOr<v1::SessionInfo> info = server_->sessions().Get(id);
    EXPECT_TRUE(info.ok()) << info.status();
    return info.ok() ? info->steps() : 0;
  }
  double Shed(const std::string& reason) {
    const std::string text = server_->metrics().TextFormat();
    const std::string key = absl::StrCat("reason=\"", reason, "\"");
    double total = 0;
    for (absl::string_view line : absl::StrSplit(text, '\n')) {
      if (!absl::StartsWith(line, "shipctl_requests_shed_total{") ||
          !absl::StrContains(line, key)) {
        continue;
      }
      double v = 0;
      if (absl::SimpleAtod(line.substr(line.rfind(' ') + 1), &v)) total += v;
    }
    return total;
  }

  const absl::Time t0_ = absl::Now();
  std::atomic<int64_t> offset_ms_{0};
  std::unique_ptr<ShipServer> server_;
  std::shared_ptr<grpc::Channel> channel_;
  std::unique_ptr<v1::ShipControl::Stub> stub_;
};

#define EXPECT_CODE(status, code)                                           \
  do {                                                                      \
    const grpc::Status s_ = (status);                                       \
    EXPECT_EQ(s_.error_code(), grpc::StatusCode::code)                      \
        << #status << ": " << s_.error_code() << " " << s_.error_message(); \
  } while (0)

TEST_F(QuotaServiceTest, APrincipalAtItsSessionQuotaIsRefusedAndOthersAreNot) {
  Start(absl::StrCat(kAliceToken, " alice sessions=2\n", kBobToken, " bob\n", kOpsToken,
                     " ops admin\n"),
        PrincipalQuota{/*max_sessions=*/3, /*max_steps_per_s=*/0});
  const std::string a1 = MustCreate(kAliceToken);
  MustCreate(kAliceToken);
  grpc::Status s = Create(kAliceToken);
  EXPECT_CODE(s, RESOURCE_EXHAUSTED);
  EXPECT_TRUE(absl::StrContains(s.error_message(), "quota")) << s.error_message();
  EXPECT_EQ(server_->sessions().size(), 2u) << "nothing was created";
  EXPECT_EQ(Shed("principal_sessions"), 1);
  // Bob has the flag default (3), whatever alice does.
  for (int i = 0; i < 3; ++i) MustCreate(kBobToken);
  EXPECT_CODE(Create(kBobToken), RESOURCE_EXHAUSTED);
  // Closing one frees a place.
  v1::CloseSessionRequest close;
  close.set_session_id(a1);
  v1::CloseSessionResponse closed;
  ASSERT_TRUE(stub_->CloseSession(Ctx(kAliceToken).get(), close, &closed).ok());
  const std::string a3 = MustCreate(kAliceToken);
  EXPECT_CODE(Create(kAliceToken), RESOURCE_EXHAUSTED);

  // An import counts against the snapshot's owner, also when an admin does it.
  v1::ExportSessionRequest exp;
  exp.set_session_id(a3);
  v1::ExportSessionResponse exported;
  ASSERT_TRUE(stub_->ExportSession(Ctx(kAliceToken).get(), exp, &exported).ok());
  v1::SessionSnapshot copy = exported.snapshot();
  copy.set_session_id(SessionManager::NewSessionId());
  v1::ImportSessionRequest imp;
  *imp.mutable_snapshot() = copy;
  v1::ImportSessionResponse imported;
  EXPECT_CODE(stub_->ImportSession(Ctx(kOpsToken).get(), imp, &imported), RESOURCE_EXHAUSTED);
  EXPECT_EQ(Shed("principal_sessions"), 4);
  exp.set_close_after_export(true);
  ASSERT_TRUE(stub_->ExportSession(Ctx(kAliceToken).get(), exp, &exported).ok());
  EXPECT_TRUE(stub_->ImportSession(Ctx(kOpsToken).get(), imp, &imported).ok());
}

TEST_F(QuotaServiceTest, APrincipalOverItsStepRateIsRefusedAndOthersAreNot) {
  Start(absl::StrCat(kAliceToken, " alice steps_per_s=3\n", kBobToken, " bob\n"));
  const std::string a = MustCreate(kAliceToken);
  const std::string b = MustCreate(kBobToken);
  // One second's worth, then refused: unary and stream alike, nothing
  // changed, with a retry hint of a third of a second.
  for (uint64_t k = 1; k <= 3; ++k) ASSERT_TRUE(Step(kAliceToken, StepAt(a, k)).ok()) << k;
  std::string retry_after;
  grpc::Status s = Step(kAliceToken, StepAt(a, 4), &retry_after);
  EXPECT_CODE(s, RESOURCE_EXHAUSTED);
  EXPECT_TRUE(absl::StrContains(s.error_message(), "quota of 3 steps/s")) << s.error_message();
  EXPECT_EQ(retry_after, "334");
  EXPECT_CODE(StreamStep(kAliceToken, StepAt(a, 4)), RESOURCE_EXHAUSTED);
  EXPECT_EQ(Steps(a), 3u);
  // Bob is not limited by alice's quota.
  for (uint64_t k = 1; k <= 20; ++k) ASSERT_TRUE(Step(kBobToken, StepAt(b, k)).ok()) << k;
  EXPECT_TRUE(StreamStep(kBobToken, StepAt(b, 21)).ok());
  EXPECT_EQ(Shed("principal_step_rate"), 2);
  // A third of a second later alice may step once more.
  offset_ms_ = 334;
  EXPECT_TRUE(Step(kAliceToken, StepAt(a, 4)).ok());
  EXPECT_CODE(Step(kAliceToken, StepAt(a, 5)), RESOURCE_EXHAUSTED);
  EXPECT_EQ(Steps(a), 4u);
}

// ------------------------------------------------------------ the client

ClientOptions ClientFor(const std::string& address, const std::string& token) {
  ClientOptions o;
  o.target = address;
  o.token = token;
  o.initial_backoff = absl::Milliseconds(20);
  o.max_backoff = absl::Milliseconds(500);
  o.reconnect_window = absl::Seconds(30);
  return o;
}

TEST(QuotaClientTest, ControlStreamAndUnaryStepRideOutTheStepRate) {
  // A real clock: the client waits for the bucket to refill.
  absl::StatusOr<TokenTable> table =
      TokenTable::Parse(absl::StrCat(kAliceToken, " alice steps_per_s=4\n"), "tokens");
  ASSERT_TRUE(table.ok());
  AuthenticatorOptions auth;
  auth.tokens = std::make_shared<const TokenTable>(*std::move(table));
  ShipServerOptions options;
  options.listen = "127.0.0.1:0";
  options.authenticator = std::make_shared<const Authenticator>(auth);
  absl::StatusOr<std::unique_ptr<ShipServer>> server = ShipServer::Start(options);
  ASSERT_TRUE(server.ok()) << server.status();
  absl::StatusOr<std::unique_ptr<ShipControlClient>> client =
      ShipControlClient::Connect(ClientFor((*server)->address(), kAliceToken));
  ASSERT_TRUE(client.ok()) << client.status();
  absl::StatusOr<v1::CreateSessionResponse> created = (*client)->CreateSession(StraightLineCreate());
  ASSERT_TRUE(created.ok()) << created.status();
  const std::string id = created->session_id();

  // 12 steps at 4 steps/s: the first 4 at once, the rest as the bucket
  // refills; every one answered, none lost or applied twice.
  std::unique_ptr<ControlStream> stream = (*client)->OpenStream();
  for (uint64_t k = 1; k <= 12; ++k) {
    absl::StatusOr<v1::StepReply> reply = stream->Step(StepAt(id, k));
    ASSERT_TRUE(reply.ok()) << k << ": " << reply.status();
    EXPECT_EQ(reply->seq(), k);
  }
  EXPECT_GT(stream->streams_opened(), 1) << "a refused step ends its stream";
  EXPECT_TRUE(stream->Close().ok());
  for (uint64_t k = 13; k <= 20; ++k) {
    absl::StatusOr<v1::StepReply> reply = (*client)->Step(StepAt(id, k));
    ASSERT_TRUE(reply.ok()) << k << ": " << reply.status();
  }
  absl::StatusOr<v1::SessionInfo> info = (*server)->sessions().Get(id);
  ASSERT_TRUE(info.ok());
  EXPECT_EQ(info->steps(), 20u);
  EXPECT_NE((*server)->metrics().TextFormat().find("reason=\"principal_step_rate\""),
            std::string::npos);
}

TEST(QuotaClientTest, ControlStreamRetriesAStreamShedAtMaxStreams) {
  ShipServerOptions options;
  options.listen = "127.0.0.1:0";
  options.max_streams = 1;
  absl::StatusOr<std::unique_ptr<ShipServer>> server = ShipServer::Start(options);
  ASSERT_TRUE(server.ok()) << server.status();
  absl::StatusOr<std::unique_ptr<ShipControlClient>> client =
      ShipControlClient::Connect(ClientFor((*server)->address(), ""));
  ASSERT_TRUE(client.ok()) << client.status();
  absl::StatusOr<v1::CreateSessionResponse> a = (*client)->CreateSession(StraightLineCreate());
  absl::StatusOr<v1::CreateSessionResponse> b = (*client)->CreateSession(StraightLineCreate());
  ASSERT_TRUE(a.ok() && b.ok());

  // The only stream slot is taken...
  std::unique_ptr<ControlStream> holder = (*client)->OpenStream();
  ASSERT_TRUE(holder->Step(StepAt(a->session_id(), 1)).ok());
  // ...and given back a little later, while the other stream is refused
  // (RESOURCE_EXHAUSTED, shed) and keeps retrying.
  std::thread release([&] {
    absl::SleepFor(absl::Milliseconds(300));
    EXPECT_TRUE(holder->Close().ok());
  });
  std::unique_ptr<ControlStream> stream = (*client)->OpenStream();
  absl::StatusOr<v1::StepReply> reply = stream->Step(StepAt(b->session_id(), 1));
  release.join();
  ASSERT_TRUE(reply.ok()) << reply.status();
  EXPECT_GT(stream->streams_opened(), 1);
  EXPECT_NE((*server)->metrics().TextFormat().find("reason=\"max_streams\""), std::string::npos);
  EXPECT_TRUE(stream->Close().ok());
}

TEST(QuotaClientTest, TheClientAndServerAgreeOnTheRetryHeader) {
  EXPECT_STREQ(kRetryAfterHeader, kRetryAfterMetadata);
}

// ------------------------------------------------------------ the binary

#ifdef SHIPCTL_SHIP_SERVER_BIN
std::string ReadAll(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  std::ostringstream out;
  out << in.rdbuf();
  return out.str();
}

std::string TempPath(const std::string& name) {
  return absl::StrCat(::testing::TempDir(), "/quota_service_test.", getpid(), ".", name);
}

// Runs ship_server with `args` to its end (bounded); its exit code, stderr in `log`.
int RunServer(const std::string& args, std::string* log) {
  const std::string log_path = TempPath("log");
  const std::string cmd = absl::StrCat("timeout 20 ", SHIPCTL_SHIP_SERVER_BIN,
                                       " --listen=127.0.0.1:0 ", args, " 2>", log_path);
  const int status = std::system(cmd.c_str());
  *log = ReadAll(log_path);
  std::remove(log_path.c_str());
  return WIFEXITED(status) ? WEXITSTATUS(status) : -1;
}

TEST(QuotaBinaryTest, TheFlagsSetTheDefaultQuotaAndNeedPrincipals) {
  std::string log;
  EXPECT_EQ(RunServer("--principal_max_sessions=1", &log), 2);
  EXPECT_TRUE(absl::StrContains(log, "per-principal quotas need principals")) << log;
  EXPECT_EQ(RunServer("--principal_max_steps_per_s=-1", &log), 2);
  const std::string tokens = TempPath("tokens");
  std::ofstream(tokens) << kAliceToken << " alice\n" << kBobToken << " bob steps_per_s=x\n";
  EXPECT_EQ(RunServer(absl::StrCat("--tokens_file=", tokens), &log), 1);
  EXPECT_TRUE(absl::StrContains(log, absl::StrCat(tokens, ":2: steps_per_s="))) << log;

  // A running server: --principal_max_sessions=1 holds alice to one session.
  std::ofstream(tokens) << kAliceToken << " alice\n" << kBobToken << " bob\n";
  // ship_server refuses a tokens file that others can read.
  std::filesystem::permissions(tokens, std::filesystem::perms::owner_read |
                                           std::filesystem::perms::owner_write);
  const std::string port_file = TempPath("port");
  const std::string pid_file = TempPath("pid");
  std::remove(port_file.c_str());
  ASSERT_EQ(
      std::system(absl::StrCat("timeout 60 ", SHIPCTL_SHIP_SERVER_BIN,
                               " --listen=127.0.0.1:0 --port_file=", port_file,
                               " --tokens_file=", tokens,
                               " --principal_max_sessions=1 2>/dev/null & echo $! >", pid_file)
                      .c_str()),
      0);
  std::string address;
  for (int i = 0; i < 200 && address.empty(); ++i) {
    absl::SleepFor(absl::Milliseconds(50));
    address = std::string(absl::StripAsciiWhitespace(ReadAll(port_file)));
  }
  ASSERT_FALSE(address.empty()) << "ship_server did not start";
  for (const char* token : {kAliceToken, kBobToken}) {
    ClientOptions o = ClientFor(address, token);
    absl::StatusOr<std::unique_ptr<ShipControlClient>> client = ShipControlClient::Connect(o);
    ASSERT_TRUE(client.ok());
    EXPECT_TRUE((*client)->CreateSession(StraightLineCreate()).ok()) << token;
    EXPECT_EQ((*client)->CreateSession(StraightLineCreate()).status().code(),
              absl::StatusCode::kResourceExhausted)
        << token;
  }
  // Ends the server this test started (its pid, SIGTERM: a graceful stop).
  const std::string pid = std::string(absl::StripAsciiWhitespace(ReadAll(pid_file)));
  ASSERT_FALSE(pid.empty());
  EXPECT_EQ(std::system(absl::StrCat("kill ", pid).c_str()), 0);
  for (int i = 0;
       i < 200 && std::system(absl::StrCat("kill -0 ", pid, " 2>/dev/null").c_str()) == 0; ++i) {
    absl::SleepFor(absl::Milliseconds(50));
  }
  for (const std::string& f : {tokens, port_file, pid_file}) std::remove(f.c_str());
}
#endif

}  // namespace
}  // namespace shipctl
