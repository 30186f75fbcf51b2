// Limits on what one request may make a server hold or send: path and label
// caps, the memory budget, replies that must fit --max_message_bytes,
// ListSessions pagination, and the import checks (creation time, an admin
// naming itself as owner).
#include <chrono>
#include <cmath>
#include <memory>
#include <set>
#include <string>
#include <vector>

#include "absl/status/status.h"
#include "absl/strings/match.h"
#include "gtest/gtest.h"
#include <grpcpp/grpcpp.h>

#include "server/service/session_limits.h"
#include "server/service/session_manager.h"
#include "server/service/ship_server.h"
#include "shipctl/v1/control_service.grpc.pb.h"
#include "tests/testing/requests.h"

namespace shipctl {
namespace {

v1::CreateSessionRequest LineRequest(const std::string& label = "") {
  v1::CreateSessionRequest req;
  req.mutable_config();
  v1::LineSegment* line = req.mutable_path()->add_segments()->mutable_line();
  line->set_length_m(1000);
  line->set_speed_mps(4);
  req.mutable_initial_pose();
  req.set_label(label);
  return req;
}

v1::CreateSessionRequest WaypointRequest(int n) {
  v1::CreateSessionRequest req;
  req.mutable_config();
  req.mutable_initial_pose();
  for (int i = 0; i < n; ++i) {
    v1::Waypoint* w = req.mutable_path()->add_waypoints();
    w->set_t_s(i);
    w->set_x_m(4.0 * i);
  }
  return req;
}

v1::StepRequest StepAt(const std::string& id, uint64_t k, bool predict = false) {
  return test_support::StepOnLine(id, k, {.want_prediction = predict});
}

SessionManagerOptions ManagerOptions() {
  SessionManagerOptions options;
  options.start_reaper = false;
  return options;
}

// --- Path and label caps ---------------------------------------------------

TEST(SessionLimitsTest, PathAndLabelBeyondTheCapsAreInvalidArgumentAndChangeNothing) {
  SessionManagerOptions options = ManagerOptions();
  options.limits.max_path_points = 100;
  options.limits.max_label_bytes = 16;
  SessionManager manager(options);

  absl::StatusOr<v1::CreateSessionResponse> too_many = manager.Create(WaypointRequest(101));
  EXPECT_EQ(too_many.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_TRUE(absl::StrContains(too_many.status().message(), "at most 100")) << too_many.status();
  EXPECT_TRUE(manager.Create(WaypointRequest(100)).ok());

  absl::StatusOr<v1::CreateSessionResponse> long_label =
      manager.Create(LineRequest(std::string(17, 'x')));
  EXPECT_EQ(long_label.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_TRUE(absl::StrContains(long_label.status().message(), "label")) << long_label.status();
  absl::StatusOr<v1::CreateSessionResponse> ok = manager.Create(LineRequest(std::string(16, 'x')));
  ASSERT_TRUE(ok.ok()) << ok.status();
  EXPECT_EQ(manager.size(), 2u);

  // A path update beyond the cap is refused and keeps the old path.
  v1::UpdateSessionRequest update;
  update.set_session_id(ok->session_id());
  update.set_update_path(true);
  *update.mutable_path() = WaypointRequest(101).path();
  EXPECT_EQ(manager.Update(update).status().code(), absl::StatusCode::kInvalidArgument);
  absl::StatusOr<v1::SessionSnapshot> snap = manager.Export(ok->session_id(), false);
  ASSERT_TRUE(snap.ok());
  EXPECT_EQ(snap->create_request().path().segments_size(), 1);

  // So is an import that carries one.
  v1::SessionSnapshot big = *snap;
  big.set_session_id(SessionManager::NewSessionId());
  *big.mutable_create_request()->mutable_path() = WaypointRequest(101).path();
  EXPECT_EQ(manager.Import(big).status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(manager.size(), 2u);
}

TEST(SessionLimitsTest, DefaultCaps) {
  const SessionLimits limits;
  EXPECT_EQ(limits.max_path_points, 50000);
  EXPECT_EQ(limits.max_label_bytes, 1024);
  const ShipServerOptions server;
  EXPECT_EQ(server.max_path_points, 50000);
  EXPECT_EQ(server.max_label_bytes, 1024);
  EXPECT_EQ(server.max_session_memory_mb, 512);
}

// --- Memory budget ----------------------------------------------------------

TEST(SessionLimitsTest, SessionsBeyondTheMemoryBudgetAreRefusedUntilOneCloses) {
  const v1::CreateSessionRequest request = LineRequest();
  absl::StatusOr<v1::ControllerConfig> config = EffectiveControllerConfig(request.config());
  ASSERT_TRUE(config.ok());
  const size_t charge = SessionMemoryCharge(request, *config);
  SessionManagerOptions options = ManagerOptions();
  options.max_session_memory_bytes = 2 * charge + charge / 2;
  SessionManager manager(options);

  absl::StatusOr<v1::CreateSessionResponse> a = manager.Create(request);
  absl::StatusOr<v1::CreateSessionResponse> b = manager.Create(request);
  ASSERT_TRUE(a.ok() && b.ok());
  EXPECT_EQ(manager.charged_memory_bytes(), 2 * charge);
  absl::StatusOr<v1::CreateSessionResponse> c = manager.Create(request);
  EXPECT_EQ(c.status().code(), absl::StatusCode::kResourceExhausted);
  EXPECT_TRUE(absl::StrContains(c.status().message(), "memory budget")) << c.status();
  EXPECT_EQ(manager.size(), 2u);

  // An import is charged as well.
  absl::StatusOr<v1::SessionSnapshot> snap = manager.Export(a->session_id(), false);
  ASSERT_TRUE(snap.ok());
  snap->set_session_id(SessionManager::NewSessionId());
  EXPECT_EQ(manager.Import(*snap).status().code(), absl::StatusCode::kResourceExhausted);

  // A longer path grows the charge; beyond the budget the update is refused.
  v1::UpdateSessionRequest update;
  update.set_session_id(b->session_id());
  update.set_update_path(true);
  *update.mutable_path() = WaypointRequest(40000).path();
  EXPECT_EQ(manager.Update(update).status().code(), absl::StatusCode::kResourceExhausted);
  EXPECT_EQ(manager.charged_memory_bytes(), 2 * charge);

  ASSERT_TRUE(manager.Close(a->session_id()).ok());
  EXPECT_EQ(manager.charged_memory_bytes(), charge);
  EXPECT_TRUE(manager.Import(*snap).ok());
  ASSERT_TRUE(manager.Close(snap->session_id()).ok());
  ASSERT_TRUE(manager.Export(b->session_id(), true).ok());
  EXPECT_EQ(manager.charged_memory_bytes(), 0u);
  EXPECT_TRUE(manager.Create(request).ok());
}

// --- Replies that must fit --max_message_bytes --------------------------------

TEST(SessionLimitsTest, LargestStepReplyBoundsRealReplies) {
  SessionManager manager(ManagerOptions());
  v1::CreateSessionRequest request = LineRequest();
  request.mutable_config()->mutable_mpc()->set_horizon(50);
  absl::StatusOr<v1::CreateSessionResponse> created = manager.Create(request);
  ASSERT_TRUE(created.ok()) << created.status();
  const size_t bound = LargestStepReply(50).ByteSizeLong();
  for (uint64_t k = 0; k < 5; ++k) {
    absl::StatusOr<v1::StepReply> reply = manager.Step(StepAt(created->session_id(), k, true));
    ASSERT_TRUE(reply.ok()) << reply.status();
    ASSERT_EQ(reply->predicted_size(), 50);
    EXPECT_LE(reply->ByteSizeLong(), bound);
  }
  absl::StatusOr<v1::SessionSnapshot> snap = manager.Export(created->session_id(), false);
  ASSERT_TRUE(snap.ok());
  v1::ExportSessionResponse exported;
  *exported.mutable_snapshot() = *snap;
  EXPECT_LE(exported.ByteSizeLong(), LargestExportBytes(*snap));
  // Not wildly above (real replies omit zero fields, up to a whole pose):
  // the bound refuses only what could really not be sent.
  EXPECT_LE(LargestExportBytes(*snap), exported.ByteSizeLong() + 30 * 50 + 400);
}

class LimitsServerTest : public ::testing::Test {
 protected:
  void Start(ShipServerOptions options) {
    options.listen = "127.0.0.1:0";
    absl::StatusOr<std::unique_ptr<ShipServer>> server = ShipServer::Start(options);
    ASSERT_TRUE(server.ok()) << server.status();
    server_ = *std::move(server);
    grpc::ChannelArguments args;
    args.SetMaxReceiveMessageSize(64 << 20);
    stub_ = v1::ShipControl::NewStub(
        grpc::CreateCustomChannel(server_->address(), grpc::InsecureChannelCredentials(), args));
  }
  static std::unique_ptr<grpc::ClientContext> Ctx() {
    auto ctx = std::make_unique<grpc::ClientContext>();
    ctx->set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(20));
    return ctx;
  }
  void TearDown() override {
    if (server_ != nullptr) server_->Shutdown(absl::ZeroDuration());
  }

  std::unique_ptr<ShipServer> server_;
  std::unique_ptr<v1::ShipControl::Stub> stub_;
};

TEST_F(LimitsServerTest, ASessionWhoseRepliesCouldNotBeSentIsRefusedAtCreate) {
  ShipServerOptions options;
  options.max_message_bytes = 8 << 10;
  Start(options);

  // N = 200 predicted poses (~6 KB) plus a snapshot's state: too big for 8 KiB.
  v1::CreateSessionRequest big = LineRequest();
  big.mutable_config()->mutable_mpc()->set_horizon(200);
  big.mutable_config()->mutable_mpc()->set_control_horizon(2);
  v1::CreateSessionResponse created;
  grpc::Status s = stub_->CreateSession(Ctx().get(), big, &created);
  EXPECT_EQ(s.error_code(), grpc::StatusCode::INVALID_ARGUMENT) << s.error_message();
  EXPECT_TRUE(absl::StrContains(s.error_message(), "max_message_bytes")) << s.error_message();
  EXPECT_EQ(server_->sessions().size(), 0u);

  // One that fits steps with predictions and exports, always.
  v1::CreateSessionRequest small = LineRequest();
  small.mutable_config()->mutable_mpc()->set_horizon(20);
  ASSERT_TRUE(stub_->CreateSession(Ctx().get(), small, &created).ok());
  for (uint64_t k = 0; k < 3; ++k) {
    v1::StepReply reply;
    s = stub_->Step(Ctx().get(), StepAt(created.session_id(), k, true), &reply);
    ASSERT_TRUE(s.ok()) << s.error_message();
  }
  v1::ExportSessionRequest ex;
  ex.set_session_id(created.session_id());
  v1::ExportSessionResponse exported;
  s = stub_->ExportSession(Ctx().get(), ex, &exported);
  EXPECT_TRUE(s.ok()) << s.error_message();
}

TEST_F(LimitsServerTest, ListSessionsPagesWhenTheSessionsExceedTheMessageSize) {
  ShipServerOptions options;
  options.max_label_bytes = 2 << 20;  // an operator's choice; the page still fits
  Start(options);
  std::vector<std::string> ids;
  for (int i = 0; i < 3; ++i) {
    v1::CreateSessionResponse created;
    grpc::Status s = stub_->CreateSession(
        Ctx().get(), LineRequest(std::string(1500000, static_cast<char>('a' + i))), &created);
    ASSERT_TRUE(s.ok()) << s.error_message();
    ids.push_back(created.session_id());
  }
  std::vector<std::string> listed;
  v1::ListSessionsRequest req;
  int pages = 0;
  do {
    v1::ListSessionsResponse page;
    grpc::Status s = stub_->ListSessions(Ctx().get(), req, &page);
    ASSERT_TRUE(s.ok()) << s.error_code() << " " << s.error_message();
    ASSERT_GT(page.sessions_size(), 0);
    for (const v1::SessionInfo& info : page.sessions()) listed.push_back(info.session_id());
    req.set_page_token(page.next_page_token());
    ASSERT_LT(++pages, 10);
  } while (!req.page_token().empty());
  EXPECT_GE(pages, 2);
  EXPECT_EQ(std::set<std::string>(listed.begin(), listed.end()),
            std::set<std::string>(ids.begin(), ids.end()));
  EXPECT_EQ(listed.size(), 3u);
}

TEST(SessionLimitsTest, ListPageHonoursPageSizeAndRejectsBadTokens) {
  SessionManager manager(ManagerOptions());
  std::vector<std::string> ids;
  for (int i = 0; i < 5; ++i) {
    absl::StatusOr<v1::CreateSessionResponse> c = manager.Create(LineRequest());
    ASSERT_TRUE(c.ok());
    ids.push_back(c->session_id());
  }
  std::vector<std::string> all;
  for (const v1::SessionInfo& info : manager.List()) all.push_back(info.session_id());

  v1::ListSessionsRequest req;
  req.set_page_size(2);
  std::vector<std::string> paged;
  std::vector<int> sizes;
  do {
    absl::StatusOr<v1::ListSessionsResponse> page = manager.ListPage(req);
    ASSERT_TRUE(page.ok()) << page.status();
    sizes.push_back(page->sessions_size());
    for (const v1::SessionInfo& info : page->sessions()) paged.push_back(info.session_id());
    req.set_page_token(page->next_page_token());
    // A session closed between pages is simply not listed; none repeats.
    if (sizes.size() == 1) {
      ASSERT_TRUE(manager.Close(all[3]).ok());
    }
  } while (!req.page_token().empty());
  EXPECT_EQ(sizes, (std::vector<int>{2, 2}));
  EXPECT_EQ(paged, (std::vector<std::string>{all[0], all[1], all[2], all[4]}));

  v1::ListSessionsRequest whole;  // page_size 0: the server's (large) default
  absl::StatusOr<v1::ListSessionsResponse> page = manager.ListPage(whole);
  ASSERT_TRUE(page.ok());
  EXPECT_EQ(page->sessions_size(), 4);
  EXPECT_TRUE(page->next_page_token().empty());

  v1::ListSessionsRequest bad;
  bad.set_page_size(-1);
  EXPECT_EQ(manager.ListPage(bad).status().code(), absl::StatusCode::kInvalidArgument);
  bad.set_page_size(0);
  for (const std::string& token : {std::string("zz"), std::string("abc"), std::string("00")}) {
    bad.set_page_token(token);
    EXPECT_EQ(manager.ListPage(bad).status().code(), absl::StatusCode::kInvalidArgument) << token;
  }
}

// --- Import checks ----------------------------------------------------------

TEST(SessionLimitsTest, ImportRefusesCreationTimesBeyondTheYear9999) {
  SessionManager manager(ManagerOptions());
  absl::StatusOr<v1::CreateSessionResponse> c = manager.Create(LineRequest());
  ASSERT_TRUE(c.ok());
  absl::StatusOr<v1::SessionSnapshot> snap = manager.Export(c->session_id(), true);
  ASSERT_TRUE(snap.ok());
  for (double t : {9.3e18, 1e300, 253402300800.0}) {
    v1::SessionSnapshot bad = *snap;
    bad.set_created_unix_s(t);
    absl::StatusOr<v1::SessionInfo> info = manager.Import(bad);
    EXPECT_EQ(info.status().code(), absl::StatusCode::kInvalidArgument) << t;
  }
  EXPECT_EQ(manager.size(), 0u);
  v1::SessionSnapshot late = *snap;
  late.set_created_unix_s(253402300799.0);  // 9999-12-31T23:59:59Z
  absl::StatusOr<v1::SessionInfo> info = manager.Import(late);
  ASSERT_TRUE(info.ok()) << info.status();
  EXPECT_TRUE(std::isfinite(info->created_unix_s()));
  // And what it exports imports again.
  absl::StatusOr<v1::SessionSnapshot> again = manager.Export(late.session_id(), true);
  ASSERT_TRUE(again.ok());
  EXPECT_TRUE(manager.Import(*again).ok());
}

TEST(SessionLimitsTest, AnAdminCannotTakeOverASessionByRewritingTheOwnerOfItsExport) {
  SessionManager manager(ManagerOptions());
  const Caller alice{"alice", false}, admin{"ops", true};
  absl::StatusOr<v1::CreateSessionResponse> c = manager.Create(LineRequest(), "alice");
  ASSERT_TRUE(c.ok());
  const std::string id = c->session_id();
  ASSERT_TRUE(manager.Step(StepAt(id, 0), nullptr, &alice).ok());

  absl::StatusOr<v1::SessionSnapshot> snap = manager.Export(id, true, &admin);
  ASSERT_TRUE(snap.ok());
  v1::SessionSnapshot forged = *snap;
  forged.set_owner("ops");
  absl::StatusOr<v1::SessionInfo> taken = manager.Import(forged, &admin);
  EXPECT_EQ(taken.status().code(), absl::StatusCode::kPermissionDenied) << taken.status();
  EXPECT_EQ(manager.size(), 0u);
  EXPECT_EQ(manager.Step(StepAt(id, 1), nullptr, &admin).status().code(),
            absl::StatusCode::kNotFound);

  // The migration an admin is for still works, and the owner keeps steering.
  absl::StatusOr<v1::SessionInfo> moved = manager.Import(*snap, &admin);
  ASSERT_TRUE(moved.ok()) << moved.status();
  EXPECT_EQ(moved->owner(), "alice");
  EXPECT_EQ(manager.Step(StepAt(id, 1), nullptr, &admin).status().code(),
            absl::StatusCode::kNotFound);
  EXPECT_TRUE(manager.Step(StepAt(id, 1), nullptr, &alice).ok());
}

TEST(SessionLimitsTest, ImportUnderAnotherTenantsLiveIdAnswersAsForAnUnknownId) {
  std::vector<std::string> removed;
  SessionManagerOptions options = ManagerOptions();
  options.on_session_removed = [&removed](const std::string& id) { removed.push_back(id); };
  SessionManager manager(options);
  const Caller alice{"alice", false}, bob{"bob", false};
  absl::StatusOr<v1::CreateSessionResponse> a = manager.Create(LineRequest("alice's"), "alice");
  absl::StatusOr<v1::CreateSessionResponse> b = manager.Create(LineRequest("bob's"), "bob");
  ASSERT_TRUE(a.ok() && b.ok());
  ASSERT_TRUE(manager.Step(StepAt(a->session_id(), 0), nullptr, &alice).ok());
  absl::StatusOr<v1::SessionSnapshot> own = manager.Export(b->session_id(), false, &bob);
  ASSERT_TRUE(own.ok());

  // Bob's snapshot under a fresh id, and under alice's live id: the same answer.
  v1::SessionSnapshot fresh = *own, probe = *own;
  fresh.set_session_id(SessionManager::NewSessionId());
  probe.set_session_id(a->session_id());
  absl::StatusOr<v1::SessionInfo> unknown = manager.Import(fresh, &bob);
  absl::StatusOr<v1::SessionInfo> foreign = manager.Import(probe, &bob);
  ASSERT_TRUE(unknown.ok()) << unknown.status();
  ASSERT_TRUE(foreign.ok()) << foreign.status();
  EXPECT_EQ(foreign->session_id(), a->session_id());
  EXPECT_EQ(foreign->owner(), "bob");
  EXPECT_EQ(foreign->label(), unknown->label());

  // And it behaves as his: he steers it, alice still steers hers, apart.
  absl::StatusOr<v1::SessionInfo> mine = manager.Get(a->session_id(), &bob);
  ASSERT_TRUE(mine.ok());
  EXPECT_EQ(mine->label(), "bob's");
  EXPECT_TRUE(manager.Step(StepAt(a->session_id(), 1), nullptr, &bob).ok());
  absl::StatusOr<v1::SessionInfo> hers = manager.Get(a->session_id(), &alice);
  ASSERT_TRUE(hers.ok());
  EXPECT_EQ(hers->label(), "alice's");
  EXPECT_EQ(hers->steps(), 1u);
  EXPECT_TRUE(manager.Step(StepAt(a->session_id(), 1), nullptr, &alice).ok());

  // A second import of either is ALREADY_EXISTS, as for any live id of one's own.
  EXPECT_EQ(manager.Import(probe, &bob).status().code(), absl::StatusCode::kAlreadyExists);
  EXPECT_EQ(manager.Import(fresh, &bob).status().code(), absl::StatusCode::kAlreadyExists);

  // The state directory's file for the id stays alice's.
  for (const v1::SessionSnapshot& s : manager.SnapshotsToSave(true)) {
    if (s.session_id() == a->session_id()) {
      EXPECT_EQ(s.owner(), "alice");
    }
  }
  // Closing bob's leaves alice's (and its file: no removal reported).
  ASSERT_TRUE(manager.Close(a->session_id(), &bob).ok());
  EXPECT_TRUE(removed.empty());
  EXPECT_EQ(manager.Get(a->session_id(), &bob).status().code(), absl::StatusCode::kNotFound);
  EXPECT_TRUE(manager.Get(a->session_id(), &alice).ok());
}

}  // namespace
}  // namespace shipctl
