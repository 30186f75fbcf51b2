// What one session may cost the server, checked before a session is made:
// the size of its path and label, the size of the largest message it can
// ever produce (a Step reply, its ExportSession snapshot), and the memory
// the session manager charges it against the server-wide budget.
#ifndef SHIPCTL_SERVER_SERVICE_SESSION_LIMITS_H_
#define SHIPCTL_SERVER_SERVICE_SESSION_LIMITS_H_

#include <cstddef>
#include <cstdint>

#include "absl/status/status.h"

#include "shipctl/v1/control_service.pb.h"

namespace shipctl {

struct SessionLimits {
  // Segments plus waypoints in one path (CreateSession, UpdateSession,
  // ImportSession). More: INVALID_ARGUMENT. <= 0: no cap.
  int max_path_points = 50000;
  // Bytes of CreateSessionRequest.label. More: INVALID_ARGUMENT. < 0: no cap.
  int max_label_bytes = 1024;
  // The server's --max_message_bytes. A session whose largest reply or
  // export would not fit is refused (INVALID_ARGUMENT) instead of failing
  // after a step was applied. <= 0: not checked.
  int64_t max_message_bytes = 0;
};

// INVALID_ARGUMENT when the path has more than max_path_points elements.
absl::Status CheckPathSize(const v1::PathSpec& path, const SessionLimits& limits);
// CheckPathSize, and the label's size.
absl::Status CheckCreateRequestSize(const v1::CreateSessionRequest& request,
                                    const SessionLimits& limits);

// The largest StepReply of a session with prediction horizon `horizon`:
// every field at its widest encoding, `horizon` predicted poses (and as many
// entries in any other repeated field). Used for size bounds only.
v1::StepReply LargestStepReply(int horizon);

// The largest ExportSessionResponse of the session `snapshot` was taken
// from (at any later step, before any UpdateSession of its path): the
// snapshot with its widest ids, counters and LargestStepReply. Its
// ImportSessionRequest and every Step reply are no larger. `extra_path_bytes`:
// the encoded size of a path (PathSpec) that belongs in the snapshot but was
// left out of it (Session::Snapshot(false)); it is added with room for the
// longer length prefixes.
size_t LargestExportBytes(const v1::SessionSnapshot& snapshot, size_t extra_path_bytes = 0);

// INVALID_ARGUMENT unless LargestExportBytes fits limits.max_message_bytes
// (always OK when that is <= 0).
absl::Status CheckRepliesFit(const v1::SessionSnapshot& snapshot, const SessionLimits& limits,
                             size_t extra_path_bytes = 0);

// Bytes a session made from `request` is charged against the memory budget:
// a part that depends only on the effective configuration (controller and
// solver matrices, which grow as the horizon squared, the GA's population,
// the cached last reply) plus 4 x the request's encoded size (its path and
// label, which the session keeps compactly). An upper bound of what the
// session allocates, checked by tests/session_memory_test.cc. `effective` is
// request.config() with its defaults filled in.
size_t SessionMemoryCharge(const v1::CreateSessionRequest& request,
                           const v1::ControllerConfig& effective);
// The same for a request of `request_bytes` encoded bytes.
size_t SessionMemoryCharge(size_t request_bytes, const v1::ControllerConfig& effective);

}  // namespace shipctl

#endif  // SHIPCTL_SERVER_SERVICE_SESSION_LIMITS_H_
