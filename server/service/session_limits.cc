#include "server/service/session_limits.h"

#include <algorithm>
#include <cstdint>
#include <limits>
#include <string>

#include "absl/strings/str_cat.h"
#include "google/protobuf/descriptor.h"
#include "google/protobuf/message.h"

namespace shipctl {
namespace {

using google::protobuf::FieldDescriptor;
using google::protobuf::Message;

// Ids are 32 hex characters (SessionManager::NewSessionId); a string field of
// a reply is given this many bytes.
constexpr int kIdChars = 32;

// Sets `field` of `m` (or adds one entry when repeated) to its widest
// encoding: varints with all bits, doubles non-zero, enums their widest
// value, strings kIdChars bytes, messages recursively.
void AddWidest(Message* m, const FieldDescriptor* field, int repeat);

void FillWidest(Message* m, int repeat) {
  const auto* d = m->GetDescriptor();
  for (int i = 0; i < d->field_count(); ++i) {
    const FieldDescriptor* f = d->field(i);
    if (f->is_repeated()) {
      for (int k = 0; k < repeat; ++k) AddWidest(m, f, repeat);
    } else {
      AddWidest(m, f, repeat);
    }
  }
}

void AddWidest(Message* m, const FieldDescriptor* f, int repeat) {
  const auto* r = m->GetReflection();
  const bool rep = f->is_repeated();
  switch (f->cpp_type()) {
    case FieldDescriptor::CPPTYPE_INT32:
      rep ? r->AddInt32(m, f, std::numeric_limits<int32_t>::min())
          : r->SetInt32(m, f, std::numeric_limits<int32_t>::min());
      break;
    case FieldDescriptor::CPPTYPE_INT64:
      rep ? r->AddInt64(m, f, std::numeric_limits<int64_t>::min())
          : r->SetInt64(m, f, std::numeric_limits<int64_t>::min());
      break;
    case FieldDescriptor::CPPTYPE_UINT32:
      rep ? r->AddUInt32(m, f, std::numeric_limits<uint32_t>::max())
          : r->SetUInt32(m, f, std::numeric_limits<uint32_t>::max());
      break;
    case FieldDescriptor::CPPTYPE_UINT64:
      rep ? r->AddUInt64(m, f, std::numeric_limits<uint64_t>::max())
          : r->SetUInt64(m, f, std::numeric_limits<uint64_t>::max());
      break;
    case FieldDescriptor::CPPTYPE_DOUBLE:
      rep ? r->AddDouble(m, f, 1.0) : r->SetDouble(m, f, 1.0);
      break;
    case FieldDescriptor::CPPTYPE_FLOAT:
      rep ? r->AddFloat(m, f, 1.0f) : r->SetFloat(m, f, 1.0f);
      break;
    case FieldDescriptor::CPPTYPE_BOOL:
      rep ? r->AddBool(m, f, true) : r->SetBool(m, f, true);
      break;
    case FieldDescriptor::CPPTYPE_ENUM: {
      // A negative number is the widest varint; else the largest.
      const auto* e = f->enum_type();
      int widest = e->value(0)->number();
      for (int i = 0; i < e->value_count(); ++i) {
        const int v = e->value(i)->number();
        if (widest >= 0 && (v < 0 || v > widest)) widest = v;
      }
      rep ? r->AddEnumValue(m, f, widest) : r->SetEnumValue(m, f, widest);
      break;
    }
    case FieldDescriptor::CPPTYPE_STRING: {
      const std::string s(kIdChars, 'f');
      rep ? r->AddString(m, f, s) : r->SetString(m, f, s);
      break;
    }
    case FieldDescriptor::CPPTYPE_MESSAGE:
      // Nested messages get no repeated entries of their own beyond 1: the
      // reply's only long lists are its own (predicted).
      FillWidest(rep ? r->AddMessage(m, f) : r->MutableMessage(m, f),
                 rep ? 1 : std::min(repeat, 1));
      break;
  }
}

}  // namespace

absl::Status CheckPathSize(const v1::PathSpec& path, const SessionLimits& limits) {
  const int64_t points = static_cast<int64_t>(path.segments_size()) + path.waypoints_size();
  if (limits.max_path_points > 0 && points > limits.max_path_points) {
    return absl::InvalidArgumentError(absl::StrCat("path has ", points,
                                                   " segments and waypoints; this server takes at "
                                                   "most ",
                                                   limits.max_path_points, " (--max_path_points)"));
  }
  return absl::OkStatus();
}

absl::Status CheckCreateRequestSize(const v1::CreateSessionRequest& request,
                                    const SessionLimits& limits) {
  if (limits.max_label_bytes >= 0 &&
      request.label().size() > static_cast<size_t>(limits.max_label_bytes)) {
    return absl::InvalidArgumentError(absl::StrCat("label has ", request.label().size(),
                                                   " bytes; this server takes at most ",
                                                   limits.max_label_bytes, " (--max_label_bytes)"));
  }
  return CheckPathSize(request.path(), limits);
}

v1::StepReply LargestStepReply(int horizon) {
  v1::StepReply reply;
  FillWidest(&reply, std::max(horizon, 0));
  return reply;
}

size_t LargestExportBytes(const v1::SessionSnapshot& snapshot, size_t extra_path_bytes) {
  v1::ExportSessionResponse widest;
  v1::SessionSnapshot& s = *widest.mutable_snapshot();
  s = snapshot;
  s.set_format_version(std::numeric_limits<uint32_t>::max());
  s.set_session_id(std::string(kIdChars, 'f'));
  s.set_has_stepped(true);
  s.set_last_seq(std::numeric_limits<uint64_t>::max());
  s.set_last_t_s(1.0);
  s.set_steps(std::numeric_limits<uint64_t>::max());
  s.set_created_unix_s(1.0);
  *s.mutable_last_reply() =
      LargestStepReply(static_cast<int>(snapshot.create_request().config().mpc().horizon()));
  // Each of the three enclosing length prefixes (path, create_request,
  // snapshot) grows by at most 5 bytes, and the path's tag takes 1.
  return widest.ByteSizeLong() + (extra_path_bytes > 0 ? extra_path_bytes + 16 : 0);
}

absl::Status CheckRepliesFit(const v1::SessionSnapshot& snapshot, const SessionLimits& limits,
                             size_t extra_path_bytes) {
  if (limits.max_message_bytes <= 0) return absl::OkStatus();
  const size_t largest = LargestExportBytes(snapshot, extra_path_bytes);
  if (largest > static_cast<size_t>(limits.max_message_bytes)) {
    return absl::InvalidArgumentError(
        absl::StrCat("this session's ExportSession reply could reach ", largest,
                     " bytes, more than the server's --max_message_bytes (",
                     limits.max_message_bytes, "); use a shorter path or horizon"));
  }
  return absl::OkStatus();
}

size_t SessionMemoryCharge(const v1::CreateSessionRequest& request,
                           const v1::ControllerConfig& effective) {
  return SessionMemoryCharge(request.ByteSizeLong(), effective);
}

size_t SessionMemoryCharge(size_t request_bytes, const v1::ControllerConfig& effective) {
  const v1::MpcConfig& mpc = effective.mpc();
  const size_t horizon = std::max<size_t>(mpc.horizon(), 1);
  const size_t control_horizon =
      std::clamp<size_t>(mpc.control_horizon() == 0 ? horizon : mpc.control_horizon(), 1, horizon);
  const size_t n = 2 * control_horizon;  // QP variables
  const size_t p = 3 * horizon;          // predicted outputs
  const size_t m = n;                    // at most one rate row per variable
  // Doubles of the controller: the QP's n x n factors (G, L, J, R, Gff, V,
  // S and the problem's Hessian), its constraint matrices (n x m), the
  // prediction's and the controller's p x n matrices, and vectors.
  size_t doubles = 10 * n * n + 3 * n * m + 4 * p * n + 64 * (n + m + p);
  if (effective.kind() == v1::CONTROLLER_KIND_LOS_PID) {
    doubles = 0;  // no prediction or solver: the fixed part covers it
  } else if (mpc.solver() == v1::SOLVER_KIND_GA) {
    // Two generations of individuals plus per-individual scalars.
    doubles += (2 * n + 16) * std::max<size_t>(mpc.ga().population(), 1);
  }
  // Fixed objects: the session, its controller and observer, the cached
  // request (config) and last reply (with `horizon` poses of ~80 bytes each
  // as protobuf objects), allocator overhead; measured well below this.
  constexpr size_t kBase = 64 << 10;
  return kBase + 8 * doubles + 128 * horizon + 4 * request_bytes;
}

}  // namespace shipctl
