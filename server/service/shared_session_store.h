// A session store shared by the replicas of one service (ship_server
// --session_store): where a session's state lives between steps, so that any
// replica can continue any session. The replica that steps a session holds a
// copy of it in memory; the store is the authority.
//
// Ownership is a fencing epoch, not a lock. A replica that takes a session
// over (Claim) increments the session's epoch; every later write names the
// epoch its writer holds and is refused when the store's is different. So a
// replica that lost a session (it was paused, partitioned, or simply slow)
// finds out at its next write, and never gets a step past the store: its
// reply is only sent after the write succeeded. Taking over never waits for
// the previous holder (there is no lease to expire), which is what makes a
// replica's crash invisible to the vessel beyond one retried step.
//
// Expiry is cluster-wide: each write sets the session's time to live (the
// server's idle timeout), so a session nobody steps disappears from the
// store, whichever replica last held it.
//
// Implementations are thread-safe. Errors: Unavailable when the store cannot
// be reached or answers in error (nothing is known to have changed);
// NotFound for a session that is not (or no longer) in the store; Aborted
// for a write fenced by a newer epoch; AlreadyExists for an Insert of an id
// that is taken.
#ifndef SHIPCTL_SERVER_SERVICE_SHARED_SESSION_STORE_H_
#define SHIPCTL_SERVER_SERVICE_SHARED_SESSION_STORE_H_

#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/time/time.h"

namespace shipctl {

// One session as the store keeps it. Byte fields are serialised protobuf
// messages of the API (proto/shipctl/v1).
struct StoredSession {
  std::string id;
  std::string owner;            // the principal that created it (SessionInfo.owner)
  int64_t created_unix_ns = 0;  // creation time; orders ListSessions
  uint64_t epoch = 0;           // the fencing epoch (1 at creation)
  std::string create_request;   // CreateSessionRequest, path included
  std::string state;            // SessionSnapshot without create_request (Session::StateSnapshot)
  // SessionInfo in two parts, so that a step writes only what it changes:
  // `info` has what changes at create and update (id, owner, configuration,
  // label, creation time), `progress` what a step changes (last seq and
  // time, steps, last activity). A reader merges progress into info.
  std::string info;
  std::string progress;
};

// What ListSessions needs of a session.
struct StoredSummary {
  std::string id;
  std::string owner;
  int64_t created_unix_ns = 0;
  std::string info;      // as StoredSession
  std::string progress;  // as StoredSession
};

// A write after a step or an update.
struct StoredUpdate {
  std::string state;
  std::string progress;
  // Set when the session's request changed (UpdateSession): written too.
  std::optional<std::string> create_request;
  std::optional<std::string> info;
};

class SharedSessionStore {
 public:
  virtual ~SharedSessionStore() = default;

  // Adds a new session at epoch 1 (the caller holds it). `ttl`: how long it
  // lives without a write; absl::InfiniteDuration() for ever.
  virtual absl::Status Insert(const StoredSession& session, absl::Duration ttl) = 0;

  // Takes the session over: its epoch is incremented, `holder` (a replica's
  // name, for operators) recorded, and the session returned with the new
  // epoch, which the caller's writes must name from now on. With
  // `required_owner`, a session owned by another principal is NotFound and
  // left untouched (a stranger's call must not take a session from its
  // holder).
  virtual absl::StatusOr<StoredSession> Claim(const std::string& id, const std::string& holder,
                                              absl::Duration ttl,
                                              const std::string* required_owner) = 0;

  // Writes a step's or update's result if the session's epoch is still
  // `epoch` (Aborted otherwise, naming both), and renews its time to live.
  // One round trip.
  virtual absl::Status Save(const std::string& id, uint64_t epoch, const StoredUpdate& update,
                            absl::Duration ttl) = 0;

  // The session as stored, without claiming it (Export).
  virtual absl::StatusOr<StoredSession> Load(const std::string& id) = 0;
  // The session's current epoch (is a copy at some epoch still the
  // holder's?). NotFound when there is none.
  virtual absl::StatusOr<uint64_t> Epoch(const std::string& id) = 0;
  // Owner, info and progress only (GetSession, and ownership checks).
  virtual absl::StatusOr<StoredSummary> Summary(const std::string& id) = 0;

  // Deletes the session. NotFound when there is none; with `epoch`, Aborted
  // (nothing deleted) when the session's epoch is another.
  virtual absl::Status Remove(const std::string& id, std::optional<uint64_t> epoch) = 0;

  // Up to `limit` sessions in creation order (then id), starting after the
  // session (after_created_unix_ns, after_id) when after_id is not empty.
  virtual absl::StatusOr<std::vector<StoredSummary>> List(int64_t after_created_unix_ns,
                                                          const std::string& after_id,
                                                          int limit) = 0;

  // A round trip to the store (readiness, the store-up gauge).
  virtual absl::Status Ping() = 0;
};

}  // namespace shipctl

#endif  // SHIPCTL_SERVER_SERVICE_SHARED_SESSION_STORE_H_
