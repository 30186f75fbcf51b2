// Session persistence and migration end to end (in-process ShipServer on
// port 0, through the C++ client library): ExportSession / ImportSession
// continue a session exactly, import validation codes, --state_dir restarts
// that are bumpless (the next reply equals an uninterrupted server's, and a
// lost reply is answered from the snapshot), periodic snapshot writes,
// removal of closed sessions' files, and bad files skipped on start.
#include <sys/stat.h>

#include <chrono>
#include <cmath>
#include <cstdlib>
#include <fstream>
#include <memory>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include "absl/strings/match.h"
#include "absl/strings/str_cat.h"
#include "absl/time/time.h"
#include "gtest/gtest.h"
#include <google/protobuf/util/field_comparator.h>
#include <google/protobuf/util/message_differencer.h>

#include "client/ship_control_client.h"
#include "server/service/session_manager.h"
#include "server/service/ship_server.h"
#include "server/service/state_store.h"
#include "tests/testing/temp_dir.h"

namespace shipctl {
namespace {

using google::protobuf::util::DefaultFieldComparator;
using google::protobuf::util::MessageDifferencer;

constexpr double kTa = 0.5;

using ::shipctl::test_support::Exists;
using ::shipctl::test_support::TempDir;

ino_t Inode(const std::string& path) {
  struct stat st;
  return ::stat(path.c_str(), &st) == 0 ? st.st_ino : 0;
}

// The snapshot in a state file, or one with an empty id when unreadable.
v1::SessionSnapshot ReadSnapshotFile(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  std::stringstream bytes;
  bytes << in.rdbuf();
  v1::SessionSnapshot snap;
  if (!snap.ParseFromString(bytes.str())) snap.Clear();
  return snap;
}

// Polls `done` every 10 ms for up to 20 s (generous: the machine may be loaded).
template <typename Pred>
bool WaitUntil(Pred done) {
  for (int i = 0; i < 2000; ++i) {
    if (done()) return true;
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
  return done();
}

enum class Kind { kMpcDirect, kMpcEkf, kMpcGa, kLosPid };

v1::CreateSessionRequest CreateRequest(Kind kind, const std::string& label = "ship") {
  v1::CreateSessionRequest req;
  v1::ControllerConfig* c = req.mutable_config();
  switch (kind) {
    case Kind::kMpcDirect:
      c->mutable_estimator()->set_lowpass_time_constant_s(2.0);  // estimator state too
      break;
    case Kind::kMpcEkf:
      c->set_observer(v1::OBSERVER_KIND_EKF);
      break;
    case Kind::kMpcGa:
      c->mutable_mpc()->set_solver(v1::SOLVER_KIND_GA);
      c->mutable_mpc()->set_horizon(10);
      c->mutable_mpc()->set_control_horizon(1);
      c->mutable_mpc()->mutable_ga()->set_population(20);
      c->mutable_mpc()->mutable_ga()->set_generations(20);
      break;
    case Kind::kLosPid:
      c->set_kind(v1::CONTROLLER_KIND_LOS_PID);
      break;
  }
  v1::PathSpec* path = req.mutable_path();
  path->mutable_start();
  path->add_segments()->mutable_line()->set_length_m(400);
  path->mutable_segments(0)->mutable_line()->set_speed_mps(4);
  v1::ArcSegment* arc = path->add_segments()->mutable_arc();
  arc->set_radius_m(200);
  arc->set_turn_angle_rad(3.0);
  arc->set_speed_mps(4);
  req.mutable_initial_pose()->set_y_m(5);
  req.set_label(label);
  return req;
}

// A deterministic pose sequence near the path, with a missing sample now and
// then, so that the observer, estimator and solver all carry state.
v1::StepRequest StepAt(const std::string& id, uint64_t k) {
  v1::StepRequest req;
  req.set_session_id(id);
  req.set_seq(k);
  const double t = kTa * static_cast<double>(k);
  req.set_t_s(t);
  if (k % 7 == 3) {
    req.set_pose_missing(true);
  } else {
    req.mutable_pose()->set_x_m(3.5 * t + 0.3 * std::sin(0.1 * static_cast<double>(k)));
    req.mutable_pose()->set_y_m(4.0 - 0.1 * t + 0.5 * std::cos(0.07 * static_cast<double>(k)));
    req.mutable_pose()->set_psi_rad(0.02 * std::sin(0.05 * static_cast<double>(k)));
  }
  req.set_want_prediction(k % 5 == 0);
  return req;
}

// Equal to 1e-9 (relative or absolute), apart from the fields that
// legitimately differ between two servers. solver_iterations is one: the
// QP solver's warm-start working set is not part of the controller's saved
// state, so the first solve after a restore starts cold and may take more
// iterations to the same solution.
::testing::AssertionResult SameReply(v1::StepReply a, v1::StepReply b) {
  for (v1::StepReply* r : {&a, &b}) {
    r->clear_session_id();
    r->clear_compute_time_us();
    r->clear_solver_iterations();
  }
  DefaultFieldComparator comparator;
  comparator.set_float_comparison(DefaultFieldComparator::APPROXIMATE);
  comparator.SetDefaultFractionAndMargin(1e-9, 1e-9);
  MessageDifferencer differencer;
  differencer.set_field_comparator(&comparator);
  std::string diff;
  differencer.ReportDifferencesToString(&diff);
  if (differencer.Compare(a, b)) return ::testing::AssertionSuccess();
  return ::testing::AssertionFailure() << diff;
}

class PersistenceTest : public ::testing::Test {
 protected:
  static std::unique_ptr<ShipServer> Start(ShipServerOptions options = {}) {
    options.listen = "127.0.0.1:0";
    absl::StatusOr<std::unique_ptr<ShipServer>> server = ShipServer::Start(options);
    EXPECT_TRUE(server.ok()) << server.status();
    return server.ok() ? *std::move(server) : nullptr;
  }
  static std::unique_ptr<ShipControlClient> Client(const ShipServer& server) {
    ClientOptions options;
    options.target = server.address();
    options.call_timeout = absl::Seconds(20);
    absl::StatusOr<std::unique_ptr<ShipControlClient>> client = ShipControlClient::Connect(options);
    EXPECT_TRUE(client.ok()) << client.status();
    return client.ok() ? *std::move(client) : nullptr;
  }
  static std::string MustCreate(ShipControlClient& c, const v1::CreateSessionRequest& req) {
    absl::StatusOr<v1::CreateSessionResponse> created = c.CreateSession(req);
    EXPECT_TRUE(created.ok()) << created.status();
    return created.ok() ? created->session_id() : "";
  }
  static v1::StepReply MustStep(ShipControlClient& c, const v1::StepRequest& req) {
    absl::StatusOr<v1::StepReply> reply = c.Step(req);
    EXPECT_TRUE(reply.ok()) << "seq " << req.seq() << ": " << reply.status();
    return reply.ok() ? *reply : v1::StepReply();
  }
};

class MigrationTest : public PersistenceTest, public ::testing::WithParamInterface<Kind> {};

TEST_P(MigrationTest, ExportImportContinuesExactlyLikeAnUninterruptedSession) {
  auto a = Start(), b = Start();
  ASSERT_NE(a, nullptr);
  ASSERT_NE(b, nullptr);
  auto ca = Client(*a), cb = Client(*b);
  // Two identical sessions on A: one stays (the reference), one moves to B.
  const std::string stay = MustCreate(*ca, CreateRequest(GetParam()));
  const std::string move = MustCreate(*ca, CreateRequest(GetParam()));
  v1::StepReply last;
  for (uint64_t k = 0; k <= 30; ++k) {
    const v1::StepReply r_stay = MustStep(*ca, StepAt(stay, k));
    last = MustStep(*ca, StepAt(move, k));
    ASSERT_TRUE(SameReply(r_stay, last)) << "k = " << k;
  }

  absl::StatusOr<v1::SessionSnapshot> snap = ca->ExportSession(move, /*close_after_export=*/true);
  ASSERT_TRUE(snap.ok()) << snap.status();
  EXPECT_EQ(snap->session_id(), move);
  EXPECT_EQ(snap->last_seq(), 30u);
  EXPECT_EQ(snap->owner(), "");
  EXPECT_GT(snap->created_unix_s(), 0);
  // Closed on A by the export.
  EXPECT_EQ(ca->GetSession(move).status().code(), absl::StatusCode::kNotFound);

  absl::StatusOr<v1::SessionInfo> info = cb->ImportSession(*snap);
  ASSERT_TRUE(info.ok()) << info.status();
  EXPECT_EQ(info->session_id(), move);
  EXPECT_EQ(info->last_seq(), 30u);
  EXPECT_EQ(info->steps(), 31u);
  EXPECT_EQ(info->label(), "ship");
  EXPECT_DOUBLE_EQ(info->created_unix_s(), snap->created_unix_s());

  // The reply to seq 30 was "lost": its retry on B is the cached reply,
  // compute time and all.
  absl::StatusOr<v1::StepReply> retry = cb->Step(StepAt(move, 30));
  ASSERT_TRUE(retry.ok()) << retry.status();
  EXPECT_TRUE(MessageDifferencer::Equals(*retry, last)) << retry->DebugString();
  EXPECT_EQ(cb->Step(StepAt(move, 29)).status().code(), absl::StatusCode::kFailedPrecondition);

  for (uint64_t k = 31; k <= 70; ++k) {
    const v1::StepReply r_stay = MustStep(*ca, StepAt(stay, k));
    const v1::StepReply r_moved = MustStep(*cb, StepAt(move, k));
    ASSERT_TRUE(SameReply(r_stay, r_moved)) << "k = " << k;
  }
}

INSTANTIATE_TEST_SUITE_P(Controllers, MigrationTest,
                         ::testing::Values(Kind::kMpcDirect, Kind::kMpcEkf, Kind::kMpcGa,
                                           Kind::kLosPid),
                         [](const ::testing::TestParamInfo<Kind>& info) {
                           switch (info.param) {
                             case Kind::kMpcDirect:
                               return "MpcDirect";
                             case Kind::kMpcEkf:
                               return "MpcEkf";
                             case Kind::kMpcGa:
                               return "MpcGa";
                             case Kind::kLosPid:
                               return "LosPid";
                           }
                           return "Unknown";
                         });

TEST_F(PersistenceTest, ExportWithoutCloseKeepsTheSessionAndUpdatesAreCarried) {
  auto a = Start(), b = Start();
  auto ca = Client(*a), cb = Client(*b);
  const std::string id = MustCreate(*ca, CreateRequest(Kind::kMpcDirect));
  for (uint64_t k = 0; k < 5; ++k) MustStep(*ca, StepAt(id, k));
  v1::UpdateSessionRequest update;
  update.set_session_id(id);
  update.set_update_weights(true);
  update.mutable_mpc()->mutable_q()->set_x(3);
  update.mutable_mpc()->mutable_q()->set_y(3);
  update.mutable_mpc()->mutable_q()->set_psi(50);
  ASSERT_TRUE(ca->UpdateSession(update).ok());

  absl::StatusOr<v1::SessionSnapshot> snap = ca->ExportSession(id);
  ASSERT_TRUE(snap.ok()) << snap.status();
  EXPECT_TRUE(ca->GetSession(id).ok()) << "export without close keeps the session";
  EXPECT_DOUBLE_EQ(snap->create_request().config().mpc().q().x(), 3);
  ASSERT_TRUE(cb->ImportSession(*snap).ok());
  for (uint64_t k = 5; k < 20; ++k) {
    ASSERT_TRUE(SameReply(MustStep(*ca, StepAt(id, k)), MustStep(*cb, StepAt(id, k))))
        << "k = " << k;
  }
}

TEST_F(PersistenceTest, ImportValidatesTheSnapshotAndChangesNothingOnError) {
  auto a = Start();
  ShipServerOptions limited;
  limited.max_sessions = 1;
  auto b = Start(limited);
  auto ca = Client(*a), cb = Client(*b);
  const std::string id = MustCreate(*ca, CreateRequest(Kind::kMpcEkf));
  for (uint64_t k = 0; k < 5; ++k) MustStep(*ca, StepAt(id, k));
  absl::StatusOr<v1::SessionSnapshot> good = ca->ExportSession(id);
  ASSERT_TRUE(good.ok()) << good.status();

  // Its id is live on A.
  EXPECT_EQ(ca->ImportSession(*good).status().code(), absl::StatusCode::kAlreadyExists);

  const auto expect_invalid = [&](const v1::SessionSnapshot& snap, const std::string& what) {
    absl::StatusOr<v1::SessionInfo> r = cb->ImportSession(snap);
    EXPECT_EQ(r.status().code(), absl::StatusCode::kInvalidArgument) << what << ": " << r.status();
    EXPECT_FALSE(r.status().message().empty()) << what;
  };
  v1::SessionSnapshot bad = *good;
  bad.set_format_version(4);
  expect_invalid(bad, "format version");
  bad = *good;
  bad.mutable_create_request()->mutable_config()->mutable_mpc()->set_horizon(kMaxHorizon + 1);
  expect_invalid(bad, "horizon over the limit");
  bad = *good;
  bad.mutable_create_request()->mutable_config()->set_sample_time_s(std::nan(""));
  expect_invalid(bad, "NaN sample time");
  bad = *good;
  bad.mutable_create_request()->mutable_config()->mutable_bounds()->mutable_min()->set_surge_n(3e5);
  expect_invalid(bad, "min >= max bounds");
  bad = *good;
  ASSERT_TRUE(bad.state().has_mpc());
  bad.mutable_state()->mutable_mpc()->mutable_plan()->RemoveLast();
  expect_invalid(bad, "plan too short");
  bad = *good;
  bad.mutable_state()->mutable_mpc()->add_plan(0.0);
  bad.mutable_state()->mutable_mpc()->add_plan(0.0);
  expect_invalid(bad, "plan too long");
  bad = *good;
  bad.mutable_state()->mutable_mpc()->clear_gate();
  expect_invalid(bad, "gate state missing");
  bad = *good;
  bad.add_controller_state(0.0);
  expect_invalid(bad, "positional state in format 3");
  bad = *good;
  bad.set_last_t_s(std::nan(""));
  expect_invalid(bad, "NaN last_t_s");
  bad = *good;
  bad.set_session_id("../../etc/passwd");
  expect_invalid(bad, "id not of the server's form");
  bad = *good;
  bad.set_session_id(absl::StrCat(id.substr(0, 31), "G"));
  expect_invalid(bad, "upper-case hex");
  bad = *good;
  bad.set_created_unix_s(-1);
  expect_invalid(bad, "negative created time");
  expect_invalid(v1::SessionSnapshot(), "empty snapshot");
  EXPECT_EQ(b->sessions().size(), 0u) << "rejected imports must not install anything";

  // A moved session keeps a full history; the limit still applies.
  ASSERT_TRUE(cb->ImportSession(*good).ok());
  bad = *good;
  bad.set_session_id(SessionManager::NewSessionId());
  EXPECT_EQ(cb->ImportSession(bad).status().code(), absl::StatusCode::kResourceExhausted);
  EXPECT_EQ(b->sessions().size(), 1u);

  EXPECT_EQ(ca->ExportSession(SessionManager::NewSessionId()).status().code(),
            absl::StatusCode::kNotFound);
  EXPECT_EQ(ca->ExportSession("").status().code(), absl::StatusCode::kInvalidArgument);
}

TEST_F(PersistenceTest, ImportedSessionKeepsItsOwnerAndOnlyTheOwnerOrAnAdminMayImport) {
  SessionManagerOptions options;
  options.start_reaper = false;
  SessionManager source(options), target(options);
  const Caller alice{"alice", false}, bob{"bob", false}, admin{"ops", true};
  absl::StatusOr<v1::CreateSessionResponse> created =
      source.Create(CreateRequest(Kind::kMpcDirect), "alice");
  ASSERT_TRUE(created.ok()) << created.status();
  const std::string id = created->session_id();
  ASSERT_TRUE(source.Step(StepAt(id, 0), nullptr, &alice).ok());
  // Someone else's session cannot be exported (it does not exist for them).
  EXPECT_EQ(source.Export(id, false, &bob).status().code(), absl::StatusCode::kNotFound);
  absl::StatusOr<v1::SessionSnapshot> snap = source.Export(id, false, &alice);
  ASSERT_TRUE(snap.ok()) << snap.status();
  EXPECT_EQ(snap->owner(), "alice");

  EXPECT_EQ(target.Import(*snap, &bob).status().code(), absl::StatusCode::kPermissionDenied);
  EXPECT_EQ(target.size(), 0u);
  absl::StatusOr<v1::SessionInfo> info = target.Import(*snap, &admin);
  ASSERT_TRUE(info.ok()) << info.status();
  EXPECT_EQ(info->owner(), "alice") << "an admin import keeps the owner";
  EXPECT_EQ(target.Step(StepAt(id, 1), nullptr, &bob).status().code(), absl::StatusCode::kNotFound);
  EXPECT_TRUE(target.Step(StepAt(id, 1), nullptr, &alice).ok());
  ASSERT_TRUE(target.Close(id).ok());
  EXPECT_TRUE(target.Import(*snap, &alice).ok()) << "the owner may import it herself";
}

TEST_F(PersistenceTest, GracefulRestartWithStateDirIsBumpless) {
  TempDir dir("persistence_test");
  ShipServerOptions persisted;
  persisted.state_dir = dir.path();
  auto reference = Start();  // never restarted
  auto server = Start(persisted);
  ASSERT_NE(server, nullptr);
  auto cr = Client(*reference);
  std::string ids[2];
  std::string ref_ids[2];
  const Kind kinds[2] = {Kind::kMpcDirect, Kind::kMpcEkf};
  v1::StepReply last[2];
  {
    auto c = Client(*server);
    for (int i = 0; i < 2; ++i) {
      ids[i] = MustCreate(*c, CreateRequest(kinds[i], absl::StrCat("ship", i)));
      ref_ids[i] = MustCreate(*cr, CreateRequest(kinds[i]));
      for (uint64_t k = 0; k <= 40; ++k) {
        last[i] = MustStep(*c, StepAt(ids[i], k));
        ASSERT_TRUE(SameReply(MustStep(*cr, StepAt(ref_ids[i], k)), last[i]));
      }
    }
  }
  const absl::StatusOr<v1::SessionInfo> before = server->sessions().Get(ids[0]);
  ASSERT_TRUE(before.ok());
  server->Shutdown(absl::Seconds(5));
  server.reset();
  EXPECT_TRUE(Exists(dir.path() + "/" + ids[0] + ".snapshot"));

  server = Start(persisted);
  ASSERT_NE(server, nullptr);
  EXPECT_EQ(server->restored_sessions(), 2);
  EXPECT_TRUE(server->state_problems().empty());
  auto c = Client(*server);
  absl::StatusOr<v1::SessionInfo> after = c->GetSession(ids[0]);
  ASSERT_TRUE(after.ok()) << after.status();
  EXPECT_EQ(after->label(), "ship0");
  EXPECT_EQ(after->last_seq(), 40u);
  EXPECT_DOUBLE_EQ(after->created_unix_s(), before->created_unix_s());
  for (int i = 0; i < 2; ++i) {
    // A step whose reply was lost in the restart is answered from the snapshot.
    absl::StatusOr<v1::StepReply> retry = c->Step(StepAt(ids[i], 40));
    ASSERT_TRUE(retry.ok()) << retry.status();
    EXPECT_TRUE(MessageDifferencer::Equals(*retry, last[i]));
    for (uint64_t k = 41; k <= 80; ++k) {
      ASSERT_TRUE(SameReply(MustStep(*cr, StepAt(ref_ids[i], k)), MustStep(*c, StepAt(ids[i], k))))
          << "session " << i << ", k = " << k;
    }
  }
}

TEST_F(PersistenceTest, SnapshotsAreWrittenPeriodicallyForChangedSessionsOnly) {
  TempDir dir("persistence_test");
  ShipServerOptions options;
  options.state_dir = dir.path();
  options.snapshot_interval = absl::Milliseconds(20);
  auto server = Start(options);
  ASSERT_NE(server, nullptr);
  auto c = Client(*server);
  const std::string busy = MustCreate(*c, CreateRequest(Kind::kMpcDirect));
  const std::string idle = MustCreate(*c, CreateRequest(Kind::kLosPid));
  const std::string busy_file = dir.path() + "/" + busy + ".snapshot";
  const std::string idle_file = dir.path() + "/" + idle + ".snapshot";
  // A new session is written at the next round, before any step.
  ASSERT_TRUE(WaitUntil([&] { return Exists(busy_file) && Exists(idle_file); }));
  EXPECT_EQ(ReadSnapshotFile(idle_file).session_id(), idle);
  const ino_t idle_inode = Inode(idle_file);

  for (uint64_t k = 0; k < 3; ++k) {
    for (uint64_t j = 0; j < 4; ++j) MustStep(*c, StepAt(busy, 4 * k + j));
    // Without a shutdown, the file catches up with the session.
    const uint64_t want = 4 * k + 3;
    ASSERT_TRUE(WaitUntil([&] {
      const v1::SessionSnapshot s = ReadSnapshotFile(busy_file);
      return s.session_id() == busy && s.has_stepped() && s.last_seq() == want;
    })) << "file never reached seq "
        << want;
  }
  // Every atomic replacement is a new file (inode); the unchanged
  // session's is not rewritten.
  EXPECT_EQ(Inode(idle_file), idle_inode);
  // A replayed step is not a change either: once a later round has run (a
  // new session's file appears), the file is still the same one.
  const ino_t busy_inode = Inode(busy_file);
  MustStep(*c, StepAt(busy, 11));
  const std::string marker = MustCreate(*c, CreateRequest(Kind::kLosPid));
  ASSERT_TRUE(WaitUntil([&] { return Exists(dir.path() + "/" + marker + ".snapshot"); }));
  EXPECT_EQ(Inode(busy_file), busy_inode);
  EXPECT_EQ(Inode(idle_file), idle_inode);
}

TEST_F(PersistenceTest, ClosedExportedAndReapedSessionsLoseTheirFiles) {
  TempDir dir("persistence_test");
  ShipServerOptions options;
  options.state_dir = dir.path();
  options.snapshot_interval = absl::Milliseconds(20);
  auto server = Start(options);
  ASSERT_NE(server, nullptr);
  auto c = Client(*server);
  const std::string closed = MustCreate(*c, CreateRequest(Kind::kMpcDirect));
  const std::string exported = MustCreate(*c, CreateRequest(Kind::kMpcDirect));
  const std::string kept = MustCreate(*c, CreateRequest(Kind::kMpcDirect));
  const auto file = [&](const std::string& id) { return dir.path() + "/" + id + ".snapshot"; };
  ASSERT_TRUE(WaitUntil(
      [&] { return Exists(file(closed)) && Exists(file(exported)) && Exists(file(kept)); }));

  ASSERT_TRUE(c->CloseSession(closed).ok());
  EXPECT_FALSE(Exists(file(closed))) << "removed before CloseSession returns";
  ASSERT_TRUE(c->ExportSession(exported, /*close_after_export=*/true).ok());
  EXPECT_FALSE(Exists(file(exported)));
  EXPECT_TRUE(c->ExportSession(kept).ok());
  EXPECT_TRUE(Exists(file(kept)));
  // Later rounds do not bring them back.
  MustStep(*c, StepAt(kept, 0));
  ASSERT_TRUE(WaitUntil([&] { return ReadSnapshotFile(file(kept)).has_stepped(); }));
  EXPECT_FALSE(Exists(file(closed)));

  server->Shutdown(absl::Seconds(5));
  server.reset();
  EXPECT_FALSE(Exists(file(closed)));
  EXPECT_FALSE(Exists(file(exported)));
  server = Start(options);
  ASSERT_NE(server, nullptr);
  EXPECT_EQ(server->restored_sessions(), 1);
  EXPECT_EQ(server->sessions().size(), 1u);
  server.reset();

  // The idle reaper removes the file too.
  ShipServerOptions reaping = options;
  reaping.idle_timeout = absl::Milliseconds(300);
  server = Start(reaping);
  ASSERT_NE(server, nullptr);
  ASSERT_TRUE(WaitUntil([&] { return server->sessions().size() == 0; }));
  EXPECT_FALSE(Exists(file(kept)));
}

TEST_F(PersistenceTest, BadStateFilesAreSkippedNotFatal) {
  TempDir dir("persistence_test");
  ShipServerOptions options;
  options.state_dir = dir.path();
  std::string good;
  {
    auto server = Start(options);
    ASSERT_NE(server, nullptr);
    auto c = Client(*server);
    good = MustCreate(*c, CreateRequest(Kind::kMpcDirect));
    MustStep(*c, StepAt(good, 0));
  }  // the destructor's shutdown writes the file
  ASSERT_TRUE(Exists(dir.path() + "/" + good + ".snapshot"));
  const std::string garbage = SessionManager::NewSessionId();
  std::ofstream(dir.path() + "/" + garbage + ".snapshot") << "this is not a snapshot";
  // Parses, but its content does not restore (another format version).
  v1::SessionSnapshot future = ReadSnapshotFile(dir.path() + "/" + good + ".snapshot");
  const std::string future_id = SessionManager::NewSessionId();
  future.set_session_id(future_id);
  future.set_format_version(99);
  std::ofstream(dir.path() + "/" + future_id + ".snapshot", std::ios::binary)
      << future.SerializeAsString();

  auto server = Start(options);
  ASSERT_NE(server, nullptr) << "bad files must not stop the server";
  EXPECT_EQ(server->restored_sessions(), 1);
  ASSERT_EQ(server->state_problems().size(), 2u);
  EXPECT_TRUE(Exists(dir.path() + "/" + garbage + ".snapshot.corrupt"));
  EXPECT_TRUE(Exists(dir.path() + "/" + future_id + ".snapshot.corrupt"));
  EXPECT_FALSE(Exists(dir.path() + "/" + future_id + ".snapshot"));
  auto c = Client(*server);
  EXPECT_TRUE(c->GetSession(good).ok());
  EXPECT_EQ(c->GetSession(future_id).status().code(), absl::StatusCode::kNotFound);

  // One server per state directory.
  ShipServerOptions second = options;
  absl::StatusOr<std::unique_ptr<ShipServer>> other = ShipServer::Start([&] {
    second.listen = "127.0.0.1:0";
    return second;
  }());
  EXPECT_EQ(other.status().code(), absl::StatusCode::kFailedPrecondition) << other.status();
}

}  // namespace
}  // namespace shipctl
