// libFuzzer target: arbitrary bytes -> shipctl.v1.fuzz.StepFuzzInput (a
// CreateSessionRequest and a sequence of steps, updates, restarts, imports
// and corrupted snapshots) run through a real shipctl::Session, as
// ship_server's SessionManager would run them. Aborts when an invariant
// breaks:
//  - a rejected Step/Update leaves Session::Snapshot byte-identical; every
//    rejection (Create/Step/Update/Restore) has a code the contract names;
//  - every fresh OK reply's applied input is finite and within the effective
//    bounds; a retry returns the cached reply unchanged;
//  - Restore(Snapshot()) succeeds and snapshots identically, and the
//    restored session then answers as the original would (bumpless, 1e-9);
//  - plus whatever ASan, UBSan and LeakSanitizer report.
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <memory>
#include <string>
#include <vector>

#include "absl/status/status.h"
#include "absl/strings/str_cat.h"
#include "google/protobuf/stubs/logging.h"
#include "google/protobuf/util/field_comparator.h"
#include "google/protobuf/util/message_differencer.h"
#include "step_fuzz_input.pb.h"

#include "session/session.h"
#include "shipctl/v1/control_service.pb.h"
#include "shipctl/v1/snapshot.pb.h"
#include "tests/fuzz/fuzz_util.h"

namespace {

// Every double of the typed controller state (snapshot.proto), singular
// (index -1) or one element of a repeated field, for the corrupt action.
struct DoubleSlot {
  google::protobuf::Message* message;
  const google::protobuf::FieldDescriptor* field;
  int index;
};

void CollectDoubles(google::protobuf::Message* m, std::vector<DoubleSlot>* out) {
  const google::protobuf::Reflection* r = m->GetReflection();
  std::vector<const google::protobuf::FieldDescriptor*> fields;
  r->ListFields(*m, &fields);
  for (const google::protobuf::FieldDescriptor* f : fields) {
    if (f->cpp_type() == google::protobuf::FieldDescriptor::CPPTYPE_DOUBLE) {
      if (f->is_repeated()) {
        for (int i = 0; i < r->FieldSize(*m, f); ++i) out->push_back({m, f, i});
      } else {
        out->push_back({m, f, -1});
      }
    } else if (f->cpp_type() == google::protobuf::FieldDescriptor::CPPTYPE_MESSAGE &&
               !f->is_repeated()) {
      CollectDoubles(r->MutableMessage(m, f), out);
    }
  }
}

}  // namespace

namespace shipctl {
namespace {

constexpr int kMaxActions = 64;

[[noreturn]] void Fail(const std::string& what) { fuzz::Fail("step_fuzzer", what); }

void Check(bool ok, const std::string& what) {
  if (!ok) Fail(what);
}

using fuzz::Cheap;

// SHIPCTL_FUZZ_VERBOSE=1: one line per call and its outcome (to read a crash's input).
bool verbose = false;
void Trace(const std::string& line) {
  if (verbose) std::fprintf(stderr, "step_fuzzer: %s\n", line.c_str());
}

// The session's state as bytes, without the wall-clock compute time (the
// only field that legitimately differs between identical calls).
std::string StateBytes(const Session& s) {
  v1::SessionSnapshot snap = s.Snapshot();
  snap.mutable_last_reply()->clear_compute_time_us();
  return snap.SerializeAsString();
}

// Whether a restored session and its original agree: numbers to 1e-9 (the
// bumpless-restart tolerance of docs/reliability.md), the rest exactly. The wall-clock
// compute time and the QP's iteration count may differ (the QP's working set
// is deliberately not part of a snapshot; mpc_controller.cc RestoreState).
bool Agree(const google::protobuf::Message& a, const google::protobuf::Message& b,
           std::string* diff) {
  google::protobuf::util::DefaultFieldComparator numbers;
  numbers.set_float_comparison(google::protobuf::util::DefaultFieldComparator::APPROXIMATE);
  numbers.SetDefaultFractionAndMargin(1e-9, 1e-9);
  numbers.set_treat_nan_as_equal(true);
  google::protobuf::util::MessageDifferencer d;
  // proto3: an unset number is 0, and 0 vs -2.6e-18 is agreement.
  d.set_message_field_comparison(google::protobuf::util::MessageDifferencer::EQUIVALENT);
  d.set_field_comparator(&numbers);
  const google::protobuf::Descriptor* reply = v1::StepReply::descriptor();
  d.IgnoreField(reply->FindFieldByName("compute_time_us"));
  d.IgnoreField(reply->FindFieldByName("solver_iterations"));
  d.ReportDifferencesToString(diff);
  return d.Compare(a, b);
}

void CheckRejection(const absl::Status& st, const std::string& before, const Session& s,
                    const char* what) {
  Check(st.code() == absl::StatusCode::kInvalidArgument ||
            st.code() == absl::StatusCode::kFailedPrecondition,
        absl::StrCat(what, " rejected with an unexpected code: ", st.ToString()));
  Check(StateBytes(s) == before, absl::StrCat(what, " was rejected (", st.ToString(),
                                              ") but changed the session's snapshot"));
}

void CheckFreshReply(const v1::StepReply& reply, const v1::StepRequest& req, const Session& s) {
  const v1::InputBounds& b = s.effective_config().bounds();
  const double u = reply.applied().surge_n(), r = reply.applied().yaw_nm();
  Check(std::isfinite(u) && std::isfinite(r),
        absl::StrCat("applied input is not finite: (", u, ", ", r, "); reply ",
                     reply.ShortDebugString()));
  Check(
      b.min().surge_n() <= u && u <= b.max().surge_n() && b.min().yaw_nm() <= r &&
          r <= b.max().yaw_nm(),
      absl::StrCat("applied input (", u, ", ", r, ") outside the bounds [", b.min().surge_n(), ", ",
                   b.max().surge_n(), "] x [", b.min().yaw_nm(), ", ", b.max().yaw_nm(), "]"));
  Check(reply.seq() == req.seq() && s.has_stepped() && s.last_seq() == req.seq() &&
            s.last_t_s() == req.t_s(),
        "an OK step did not record its seq and t_s");
}

// Restores `snap`; when that succeeds the result must round-trip: its own
// snapshot restores to an identical session.
absl::StatusOr<std::unique_ptr<Session>> RestoreChecked(const v1::SessionSnapshot& snap) {
  absl::StatusOr<std::unique_ptr<Session>> r = Session::Restore(snap);
  if (!r.ok()) {
    Check(r.status().code() == absl::StatusCode::kInvalidArgument,
          absl::StrCat("Restore rejected with an unexpected code: ", r.status().ToString()));
    return r;
  }
  const v1::SessionSnapshot again = (*r)->Snapshot();
  absl::StatusOr<std::unique_ptr<Session>> r2 = Session::Restore(again);
  Check(r2.ok(),
        absl::StrCat("Restore of a restored session's snapshot failed: ", r2.status().ToString()));
  Check((*r2)->Snapshot().SerializeAsString() == again.SerializeAsString(),
        "Restore(Snapshot()) does not reproduce the snapshot");
  return r;
}

// Runs one Step on `s` with every invariant; returns the reply or status.
absl::StatusOr<v1::StepReply> CheckedStep(Session& s, const v1::StepRequest& req) {
  const std::string before = StateBytes(s);
  const bool retry = s.has_stepped() && req.seq() == s.last_seq();
  const v1::StepReply cached = s.Snapshot().last_reply();
  absl::StatusOr<v1::StepReply> reply = s.Step(req);
  if (!reply.ok()) {
    CheckRejection(reply.status(), before, s, "Step");
  } else if (retry) {
    Check(reply->SerializeAsString() == cached.SerializeAsString(),
          "a retry did not return the cached reply");
    Check(StateBytes(s) == before, "a retry changed the session");
  } else {
    CheckFreshReply(*reply, req, s);
  }
  return reply;
}

absl::Status CheckedUpdate(Session& s, const v1::UpdateSessionRequest& req) {
  const std::string before = StateBytes(s);
  absl::Status st = s.Update(req);
  if (!st.ok()) CheckRejection(st, before, s, "Update");
  return st;
}

void Run(const v1::fuzz::StepFuzzInput& input) {
  absl::StatusOr<std::unique_ptr<Session>> created = Session::Create(input.create());
  if (!created.ok()) {
    Trace(absl::StrCat("create: ", created.status().ToString()));
    Check(created.status().code() == absl::StatusCode::kInvalidArgument,
          absl::StrCat("Create rejected with an unexpected code: ", created.status().ToString()));
    return;
  }
  Trace(absl::StrCat("create: OK, ", input.actions_size(), " actions"));
  std::unique_ptr<Session> s = *std::move(created);
  // After a restart: the original session, which must keep agreeing with `s`.
  std::unique_ptr<Session> original;

  for (const v1::fuzz::Action& action : input.actions()) {
    switch (action.kind_case()) {
      case v1::fuzz::Action::kStep: {
        absl::StatusOr<v1::StepReply> reply = CheckedStep(*s, action.step());
        Trace(absl::StrCat("step seq ", action.step().seq(), " t ", action.step().t_s(), ": ",
                           reply.ok() ? absl::StrCat("OK applied (", reply->applied().surge_n(),
                                                     ", ", reply->applied().yaw_nm(), ")")
                                      : reply.status().ToString()));
        if (original != nullptr) {
          absl::StatusOr<v1::StepReply> expected = CheckedStep(*original, action.step());
          Check(reply.status() == expected.status(),
                absl::StrCat("after a restart Step says ", reply.status().ToString(),
                             ", the original ", expected.status().ToString()));
          std::string diff;
          if (reply.ok() && !Agree(*reply, *expected, &diff)) {
            Fail(absl::StrCat("after a restart the reply differs from the original's:\n", diff));
          }
        }
        break;
      }
      case v1::fuzz::Action::kUpdate: {
        absl::Status st = CheckedUpdate(*s, action.update());
        Trace(absl::StrCat("update: ", st.ToString()));
        if (original != nullptr) {
          absl::Status expected = CheckedUpdate(*original, action.update());
          Check(st == expected, absl::StrCat("after a restart Update says ", st.ToString(),
                                             ", the original ", expected.ToString()));
        }
        break;
      }
      case v1::fuzz::Action::kRestart: {
        const v1::SessionSnapshot snap = s->Snapshot();
        absl::StatusOr<std::unique_ptr<Session>> restored = Session::Restore(snap);
        Check(restored.ok(), absl::StrCat("Restore of the session's own snapshot failed: ",
                                          restored.status().ToString()));
        Check((*restored)->Snapshot().SerializeAsString() == snap.SerializeAsString(),
              "the restored session's snapshot differs from the one it was restored from");
        Trace("restart: OK");
        original = std::move(s);
        s = *std::move(restored);
        break;
      }
      case v1::fuzz::Action::kImport: {
        if (!Cheap(action.import().create_request().config())) break;
        absl::StatusOr<std::unique_ptr<Session>> imported = RestoreChecked(action.import());
        Trace(absl::StrCat("import: ", imported.status().ToString()));
        if (imported.ok()) {
          s = *std::move(imported);
          original.reset();
        }
        break;
      }
      case v1::fuzz::Action::kCorrupt: {
        v1::SessionSnapshot snap = s->Snapshot();
        std::vector<DoubleSlot> slots;
        CollectDoubles(snap.mutable_state(), &slots);
        const size_t n = slots.size();
        if (n == 0) break;
        for (const v1::fuzz::StateEdit& e : action.corrupt().edits()) {
          const DoubleSlot& d = slots[e.index() % n];
          const google::protobuf::Reflection* r = d.message->GetReflection();
          if (d.index < 0) {
            r->SetDouble(d.message, d.field, e.value());
          } else {
            r->SetRepeatedDouble(d.message, d.field, d.index, e.value());
          }
        }
        absl::StatusOr<std::unique_ptr<Session>> corrupted = RestoreChecked(snap);
        Trace(absl::StrCat("corrupt: ", corrupted.status().ToString()));
        if (corrupted.ok()) {
          s = *std::move(corrupted);
          original.reset();
        }
        break;
      }
      case v1::fuzz::Action::KIND_NOT_SET:
        break;
    }
    std::string diff;
    if (original != nullptr && !Agree(s->Snapshot(), original->Snapshot(), &diff)) {
      Fail(
          absl::StrCat("after a restart the session's state differs from the original's:\n", diff));
    }
  }
}

}  // namespace
}  // namespace shipctl

extern "C" int LLVMFuzzerInitialize(int* argc, char*** argv) {
  const char* v = std::getenv("SHIPCTL_FUZZ_VERBOSE");
  shipctl::verbose = v != nullptr && *v != '\0' && *v != '0';
  // Quiet protobuf's ERROR lines (invalid UTF-8, ...): every other input has one.
  if (!shipctl::verbose) {
    google::protobuf::SetLogHandler(
        [](google::protobuf::LogLevel, const char*, int, const std::string&) {});
  }
  return 0;
}

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  shipctl::v1::fuzz::StepFuzzInput input;
  // Bytes that are not a message never reach a session (gRPC rejects them).
  if (!input.ParseFromArray(data, static_cast<int>(size))) return 0;
  if (input.actions_size() > shipctl::kMaxActions) return -1;
  if (!shipctl::Cheap(input.create().config())) return -1;
  shipctl::Run(input);
  return 0;
}
