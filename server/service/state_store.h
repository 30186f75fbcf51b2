// The on-disk session store behind ship_server --state_dir: one file per
// session, DIR/<id>.snapshot, holding a binary v1::SessionSnapshot. Pure
// file I/O and protobuf (no gRPC, no SessionManager), so it can be tested on
// its own; SnapshotWriter runs the periodic writes on a thread.
//
// Durability: a file is replaced atomically (write DIR/<id>.snapshot.tmp,
// make it durable, rename over the old file, fsync DIR), so a crash at any
// point leaves either the old or the new snapshot, never a torn one.
//
// Integrity: the serialised snapshot is followed by a trailer holding the
// CRC-32C of those bytes, encoded as an unknown protobuf field (the largest
// field number, fixed32), so the file is still a valid SessionSnapshot to
// any parser. Load checks it: a damaged file (a flipped bit, a truncation)
// is quarantined, not loaded. Files without the trailer (written before it
// existed) load as before, unchecked; the next write adds it.
#ifndef SHIPCTL_SERVER_SERVICE_STATE_STORE_H_
#define SHIPCTL_SERVER_SERVICE_STATE_STORE_H_

#include <condition_variable>
#include <cstdint>
#include <functional>
#include <memory>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

#include "absl/base/thread_annotations.h"
#include "absl/container/flat_hash_set.h"
#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/strings/string_view.h"
#include "absl/time/time.h"

#include "shipctl/v1/control_service.pb.h"

namespace shipctl {

// Whether `id` has the server's session id form: 32 lowercase hex
// characters (SessionManager::NewSessionId). Only such ids become file
// names, so no id can name a path outside the directory.
bool IsValidSessionId(absl::string_view id);

// CRC-32C (Castagnoli) of `data`.
uint32_t Crc32c(absl::string_view data);

// The serialised snapshot inside a state file's bytes: without the checksum
// trailer (`checksummed` = true) when it has one and the CRC matches;
// DataLoss when it has one and the CRC does not match; the whole file
// (`checksummed` = false) when it has none (an older file).
absl::StatusOr<absl::string_view> SnapshotPayload(absl::string_view file, bool* checksummed);

// Thread-safe. Holds an exclusive flock on DIR/.lock for its lifetime, so two
// servers cannot share a state directory (the kernel drops the lock when the
// process dies, kill -9 included).
class StateStore {
 public:
  // Opens `dir`, creating it (mode 0700) if missing, takes the lock and
  // deletes temporary files left by an interrupted write. InvalidArgument for
  // an empty path, FailedPrecondition when another process holds the lock,
  // Unavailable for other I/O errors (not a directory, no permission...).
  static absl::StatusOr<std::unique_ptr<StateStore>> Open(const std::string& dir);
  ~StateStore();

  StateStore(const StateStore&) = delete;
  StateStore& operator=(const StateStore&) = delete;

  // Writes each snapshot to DIR/<session_id>.snapshot, atomically per file.
  // The data of every file is made durable before any rename (fsync of each
  // file for small batches; above kSyncfsThreshold files one syncfs(2) of the
  // directory's file system, the same guarantee at one device flush instead
  // of one per file), then the renames, then one fsync of DIR. Snapshots
  // whose id is not IsValidSessionId are skipped (InvalidArgument).
  //
  // Removal wins over a write in flight: a Remove(id) that starts during the
  // batch keeps the batch from re-creating that file, and `keep` (optional)
  // is asked just before each rename, under the lock Remove takes; a file is
  // not installed when it returns false. So a caller that drops a session
  // from its own books first and calls Remove second never finds it
  // resurrected by a batch that had already read it. Returns the first
  // error; `failed` (optional) receives the ids not written.
  using Keep = std::function<bool(const std::string& session_id)>;
  absl::Status Write(const std::vector<v1::SessionSnapshot>& snapshots,
                     std::vector<std::string>* failed = nullptr, const Keep& keep = nullptr);
  absl::Status Write(const v1::SessionSnapshot& snapshot);
  static constexpr size_t kSyncfsThreshold = 4;

  // Deletes DIR/<id>.snapshot (durably: fsync of DIR). OK when there is no
  // such file; InvalidArgument for an invalid id.
  absl::Status Remove(const std::string& session_id);

  struct Loaded {
    std::vector<v1::SessionSnapshot> snapshots;  // oldest session first
    // One line per file that was skipped, e.g. "abc.snapshot: not a
    // SessionSnapshot (quarantined as abc.snapshot.corrupt)".
    std::vector<std::string> problems;
  };
  // Reads every DIR/*.snapshot. A file that cannot be read or parsed, whose
  // checksum does not match (SnapshotPayload), whose name is not
  // <valid id>.snapshot or whose session_id differs from its name is renamed
  // to <name>.corrupt (kept for inspection, never loaded again) and reported
  // in `problems`; nothing here is fatal. Other files
  // are ignored. Does not check the snapshot's content (Session::Restore
  // does; see Quarantine).
  Loaded Load();

  // Renames DIR/<id>.snapshot to DIR/<id>.snapshot.corrupt: for a file that
  // parsed but whose snapshot was rejected (e.g. by Session::Restore).
  absl::Status Quarantine(const std::string& session_id);

  const std::string& dir() const { return dir_; }
  // DIR/<id>.snapshot.
  std::string PathFor(absl::string_view session_id) const;

 private:
  StateStore(std::string dir, int dir_fd, int lock_fd);
  absl::Status SyncDir();

  const std::string dir_;
  const int dir_fd_;
  const int lock_fd_;

  std::mutex batch_mu_;  // one Write at a time
  // Held only around single renames and unlinks, so Remove never waits for
  // a batch's writes or syncs.
  std::mutex files_mu_;
  bool batch_active_ ABSL_GUARDED_BY(files_mu_) = false;
  absl::flat_hash_set<std::string> removed_during_batch_ ABSL_GUARDED_BY(files_mu_);
};

// Writes changed sessions to a StateStore every `interval` on a thread of
// its own. `collect(all)` returns the snapshots to write: those changed since
// they were last returned, or every session when `all` is true (used for the
// round after a failed write, so nothing is left stale). `keep(id)` says
// whether a session is still live when its file is installed (StateStore::
// Write); null: always. Errors go to `log`.
class SnapshotWriter {
 public:
  using Collect = std::function<std::vector<v1::SessionSnapshot>(bool all)>;
  using Log = std::function<void(const std::string&)>;

  SnapshotWriter(StateStore* store, absl::Duration interval, Collect collect, StateStore::Keep keep,
                 Log log);
  ~SnapshotWriter();  // Stop()

  // Stops and joins the thread (idempotent); no final write (Flush does that,
  // once the server has drained).
  void Stop();
  // One round now, on the caller's thread: collect(all) with all = true
  // after a failed round, else the changed sessions. Call after Stop.
  absl::Status Flush();
  // Rounds completed so far (for tests).
  int rounds() const;

 private:
  void Loop();
  absl::Status RunRound();

  StateStore* const store_;
  const absl::Duration interval_;
  const Collect collect_;
  const StateStore::Keep keep_;
  const Log log_;

  mutable std::mutex mu_;
  std::condition_variable cv_;
  bool stop_ ABSL_GUARDED_BY(mu_) = false;
  int rounds_ ABSL_GUARDED_BY(mu_) = 0;
  bool last_failed_ ABSL_GUARDED_BY(mu_) = false;
  std::thread thread_;
};

}  // namespace shipctl

#endif  // SHIPCTL_SERVER_SERVICE_STATE_STORE_H_
