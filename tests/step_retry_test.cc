// A seq names one request, as an idempotency key does: a repeat of the last
// seq with the same request is a retry (the cached reply), with a different
// one it is FAILED_PRECONDITION and changes nothing. The request's
// fingerprint travels in snapshots, so the rule holds after a restart or a
// migration too.
#include <memory>
#include <string>

#include "absl/strings/match.h"
#include "google/protobuf/util/message_differencer.h"
#include <gtest/gtest.h>

#include "server/service/session_manager.h"
#include "session/session.h"

namespace shipctl {
namespace {

using google::protobuf::util::MessageDifferencer;

constexpr uint64_t kEmptyFingerprint = 9959888891201391812ull;
constexpr uint64_t kStepAt7Fingerprint = 6765136848444104774ull;

v1::CreateSessionRequest Request() {
  v1::CreateSessionRequest r;
  v1::LineSegment* l = r.mutable_path()->add_segments()->mutable_line();
  l->set_length_m(3000);
  l->set_speed_mps(4);
  r.mutable_initial_pose()->set_y_m(10);
  return r;
}

v1::StepRequest StepAt(uint64_t k) {
  v1::StepRequest r;
  r.set_seq(k);
  r.set_t_s(0.5 * static_cast<double>(k - 1));
  r.mutable_pose()->set_x_m(2.0 * static_cast<double>(k));
  r.mutable_pose()->set_y_m(10);
  return r;
}

std::unique_ptr<Session> SteppedSession(int steps) {
  absl::StatusOr<std::unique_ptr<Session>> s = Session::Create(Request());
  EXPECT_TRUE(s.ok()) << s.status();
  for (int k = 1; k <= steps; ++k) EXPECT_TRUE((*s)->Step(StepAt(k)).ok());
  return *std::move(s);
}

// Every way a repeat of `seq` can differ from the original.
std::vector<v1::StepRequest> Variants(uint64_t seq) {
  std::vector<v1::StepRequest> out(6, StepAt(seq));
  out[0].mutable_pose()->set_x_m(123.0);
  out[1].set_t_s(out[1].t_s() + 0.25);
  out[2].set_pose_missing(true);
  out[3].set_want_prediction(true);
  for (int i = 0; i < 20; ++i) out[4].add_reference_preview()->set_x_m(i);
  out[5].mutable_pose()->set_psi_rad(1e-12);
  return out;
}

TEST(StepRetryTest, ARepeatWithADifferentRequestIsFailedPreconditionAndChangesNothing) {
  std::unique_ptr<Session> s = SteppedSession(5);
  std::unique_ptr<Session> twin = SteppedSession(5);
  absl::StatusOr<v1::StepReply> last = s->Step(StepAt(5));  // the retry
  ASSERT_TRUE(last.ok());
  for (const v1::StepRequest& v : Variants(5)) {
    absl::StatusOr<v1::StepReply> r = s->Step(v);
    EXPECT_EQ(r.status().code(), absl::StatusCode::kFailedPrecondition) << v.ShortDebugString();
    EXPECT_TRUE(absl::StrContains(r.status().message(), "seq 5 was already used")) << r.status();
  }
  EXPECT_EQ(s->steps(), 5u);
  EXPECT_EQ(s->last_seq(), 5u);
  // The exact repeat is still the cached reply, the session_id aside (the
  // server routes by it; the reply carries the session's own).
  v1::StepRequest same = StepAt(5);
  same.set_session_id("routed-elsewhere");
  absl::StatusOr<v1::StepReply> again = s->Step(same);
  ASSERT_TRUE(again.ok()) << again.status();
  EXPECT_TRUE(MessageDifferencer::Equals(*again, *last));
  // And the session carries on exactly as its untouched twin.
  absl::StatusOr<v1::StepReply> a = s->Step(StepAt(6));
  absl::StatusOr<v1::StepReply> b = twin->Step(StepAt(6));
  ASSERT_TRUE(a.ok() && b.ok());
  a->set_compute_time_us(0);
  b->set_compute_time_us(0);
  EXPECT_TRUE(MessageDifferencer::Equals(*a, *b));
}

TEST(StepRetryTest, TheRuleSurvivesASnapshotAndOldSnapshotsKeepTheOldRule) {
  std::unique_ptr<Session> s = SteppedSession(3);
  const v1::SessionSnapshot snap = s->Snapshot();
  EXPECT_NE(snap.last_request_fingerprint(), 0u);
  absl::StatusOr<std::unique_ptr<Session>> restored = Session::Restore(snap);
  ASSERT_TRUE(restored.ok()) << restored.status();
  EXPECT_EQ((*restored)->Step(Variants(3)[0]).status().code(),
            absl::StatusCode::kFailedPrecondition);
  absl::StatusOr<v1::StepReply> cached = (*restored)->Step(StepAt(3));
  ASSERT_TRUE(cached.ok()) << cached.status();
  EXPECT_TRUE(MessageDifferencer::Equals(*cached, snap.last_reply()));

  // A snapshot written before fingerprints existed: any repeat of its last
  // seq is answered from the cache, as it was then.
  v1::SessionSnapshot old = snap;
  old.clear_last_request_fingerprint();
  absl::StatusOr<std::unique_ptr<Session>> from_old = Session::Restore(old);
  ASSERT_TRUE(from_old.ok()) << from_old.status();
  absl::StatusOr<v1::StepReply> r = (*from_old)->Step(Variants(3)[0]);
  ASSERT_TRUE(r.ok()) << r.status();
  EXPECT_TRUE(MessageDifferencer::Equals(*r, snap.last_reply()));
}

TEST(StepRetryTest, TheRuleHoldsAcrossExportAndImport) {
  SessionManagerOptions options;
  options.start_reaper = false;
  SessionManager a(options), b(options);
  absl::StatusOr<v1::CreateSessionResponse> created = a.Create(Request());
  ASSERT_TRUE(created.ok()) << created.status();
  const std::string id = created->session_id();
  for (uint64_t k = 1; k <= 4; ++k) {
    v1::StepRequest r = StepAt(k);
    r.set_session_id(id);
    ASSERT_TRUE(a.Step(r).ok());
  }
  absl::StatusOr<v1::SessionSnapshot> snap = a.Export(id, /*close_after=*/true);
  ASSERT_TRUE(snap.ok()) << snap.status();
  ASSERT_TRUE(b.Import(*snap).ok());
  v1::StepRequest different = Variants(4)[1];
  different.set_session_id(id);
  EXPECT_EQ(b.Step(different).status().code(), absl::StatusCode::kFailedPrecondition);
  v1::StepRequest same = StepAt(4);
  same.set_session_id(id);
  bool replayed = false;
  absl::StatusOr<v1::StepReply> r = b.Step(same, &replayed);
  ASSERT_TRUE(r.ok()) << r.status();
  EXPECT_TRUE(replayed);
}

TEST(StepRetryTest, TheFingerprintCoversEveryFieldButTheSessionId) {
  const v1::StepRequest base = StepAt(7);
  const uint64_t f = StepRequestFingerprint(base);
  EXPECT_NE(f, 0u);
  v1::StepRequest with_id = base;
  with_id.set_session_id("0123456789abcdef0123456789abcdef");
  EXPECT_EQ(StepRequestFingerprint(with_id), f);
  v1::StepRequest other_seq = base;
  other_seq.set_seq(8);
  EXPECT_NE(StepRequestFingerprint(other_seq), f);
  for (const v1::StepRequest& v : Variants(7)) {
    EXPECT_NE(StepRequestFingerprint(v), f) << v.ShortDebugString();
  }
  // Snapshots store it: the algorithm may not change (MurmurHash64A of the
  // serialisation without session_id; values from this implementation).
  EXPECT_EQ(StepRequestFingerprint(v1::StepRequest()), kEmptyFingerprint);
  EXPECT_EQ(f, kStepAt7Fingerprint);
}

}  // namespace
}  // namespace shipctl
