// Owns the controller sessions of one server: ids, limits, per-session
// locking and idle reaping. Protobuf types only, no gRPC, so it can be
// unit-tested and reused by other front ends.
#ifndef SHIPCTL_SERVER_SERVICE_SESSION_MANAGER_H_
#define SHIPCTL_SERVER_SERVICE_SESSION_MANAGER_H_

#include <array>
#include <atomic>
#include <condition_variable>
#include <cstddef>
#include <cstdint>
#include <functional>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <thread>
#include <vector>

#include "absl/base/thread_annotations.h"
#include "absl/container/flat_hash_map.h"
#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/time/clock.h"
#include "absl/time/time.h"
#include "session/session.h"

#include "server/service/session_limits.h"
#include "server/service/shared_session_store.h"
#include "server/service/step_history.h"
#include "shipctl/v1/control_service.pb.h"

namespace shipctl {

struct SessionManagerOptions {
  // Create beyond this many live sessions is RESOURCE_EXHAUSTED.
  int max_sessions = 1000;
  // Caps on one session's path, label and largest message (Create, Update
  // of the path, Import): INVALID_ARGUMENT beyond them.
  SessionLimits limits;
  // Server-wide memory budget: each session is charged SessionMemoryCharge
  // bytes while it lives; a Create, Import or path Update that would take
  // the total beyond this is RESOURCE_EXHAUSTED. 0: no budget.
  size_t max_session_memory_bytes = 0;
  // Steps each session keeps for the live view (step_history.h; RecentSteps);
  // StepHistory::BytesFor of it is added to each session's memory charge.
  // 0: none kept.
  size_t step_history = 0;
  // A session with no successful Step or Update for this long is closed by
  // the reaper. absl::InfiniteDuration() (or <= 0) disables reaping.
  absl::Duration idle_timeout = absl::Seconds(600);
  // How often the reaper thread looks; 0 picks idle_timeout / 4 clamped to
  // [10 ms, 10 s].
  absl::Duration reap_interval = absl::ZeroDuration();
  // False: no reaper thread; call ReapIdle() yourself (tests).
  bool start_reaper = true;
  // Wall clock for created/last-active times and idleness (injectable for tests).
  std::function<absl::Time()> clock = [] { return absl::Now(); };
  // Called with the number of live sessions whenever it changes (under the
  // manager's map lock: keep it cheap, e.g. a gauge).
  std::function<void(size_t)> on_active_sessions;
  // Called once per session the reaper closes.
  std::function<void()> on_session_reaped;
  // Called with the id of every session that goes away (Close, the reaper,
  // Export with close_after), once it has left the map, outside the
  // manager's locks (the state directory deletes its file here).
  std::function<void(const std::string& session_id)> on_session_removed;

  // A session store shared with other replicas (shared_session_store.h);
  // null: sessions live in this process only. With one:
  //  - Create and Import write the session to the store before answering;
  //    every fresh Step and every Update writes its result, conditional on
  //    this replica's epoch, before the reply (a replayed step writes
  //    nothing: its state is already there);
  //  - a Step or Update of a session this replica does not hold takes it
  //    over from the store (epoch + 1) and continues it exactly;
  //  - a write the store refuses (another replica took the session over;
  //    it expired or was closed elsewhere; the store is unreachable) drops
  //    this replica's copy, so it never answers from it again, and the call
  //    fails: UNAVAILABLE (retry: the next attempt reloads the session
  //    wherever it lands) or NOT_FOUND (gone);
  //  - Get, List, Export and Close answer from the store, for the whole
  //    cluster; idle expiry is the store's (the idle timeout as a time to
  //    live), and this replica only forgets copies idle for
  //    min(idle_timeout, local_copy_idle);
  //  - max_sessions, the memory budget and the principal quotas count the
  //    copies this replica holds.
  // Not owned; must outlive the manager. Not combinable with a state
  // directory (SnapshotsToSave is for one process's sessions).
  SharedSessionStore* shared_store = nullptr;
  // This replica's name in the store (who holds a session), for operators.
  std::string replica_id;
  absl::Duration local_copy_idle = absl::Seconds(60);
  // A session taken over from the store (kTakeover), or a copy dropped
  // because the store refused its write: fenced by a newer epoch (kFenced),
  // gone from the store (kGone) or unreachable (kStoreError).
  enum class StoreEvent { kTakeover, kFenced, kGone, kStoreError };
  std::function<void(StoreEvent)> on_store_event;
};

// Who a call is made for. A session belongs to the principal that created it
// (SessionInfo.owner). To any other caller it does not exist: NOT_FOUND with
// the same message as an unknown id, and it is left out of List. An admin may
// also read (Get, List) and close any session, but only the owner may steer
// it (Step, Update). Without authentication every caller is the anonymous
// principal "" and sees every session.
struct Caller {
  std::string principal;
  bool admin = false;

  // May see (Get, List) and close a session owned by `owner`.
  bool CanManage(const std::string& owner) const { return admin || principal == owner; }
  // May step or update it.
  bool CanSteer(const std::string& owner) const { return principal == owner; }
};

// Thread-safe. The map of sessions has its own mutex, held only to look up,
// insert or erase; each session has a mutex of its own (the step lock), held
// for a whole Step/Update/Export/Close, so steps on different sessions run in
// parallel and steps on one session are serialised. After each committed
// change the session's state is published as an immutable copy: Get, List
// and SnapshotsToSave read that copy and never wait for a step in progress
// (a step of seconds stalls only its own session). (std::mutex rather than
// absl::Mutex: the latter lives in Debian's uninstrumented libabsl and is
// invisible to TSan.)
class SessionManager {
 public:
  explicit SessionManager(SessionManagerOptions options = {});
  ~SessionManager();  // Stops the reaper.

  SessionManager(const SessionManager&) = delete;
  SessionManager& operator=(const SessionManager&) = delete;

  // Access control: the per-session calls below take an optional `caller`;
  // null means a trusted in-process call (tests, persistence) that skips the
  // ownership check. The service always passes one.

  // Validates the request (Session::Create) and adds a session under a fresh
  // id, owned by `owner` (a principal name; "" = anonymous). RESOURCE_EXHAUSTED
  // at the session limit, INVALID_ARGUMENT for a bad configuration.
  // `max_owner_sessions` > 0: also RESOURCE_EXHAUSTED (IsQuotaExceeded,
  // quota.h) when `owner` already owns that many sessions.
  absl::StatusOr<v1::CreateSessionResponse> Create(const v1::CreateSessionRequest& request,
                                                   const std::string& owner = "",
                                                   int max_owner_sessions = 0);

  // Session::Step on request.session_id, serialised with other calls on that
  // session. The reply's session_id is set. NOT_FOUND for an unknown id; the
  // session's own codes otherwise (a rejected step changes nothing).
  // `replayed` (optional) tells whether the reply was the cached one (a retry).
  // NOT_FOUND also when `caller` may not steer the session (Caller::CanSteer).
  // The step's work is bounded by the control::StepBudget installed on the
  // calling thread (if any; see Session::Step for the session's own bound):
  // DEADLINE_EXCEEDED, nothing changed, when it is already exhausted once
  // the session's lock is held.
  absl::StatusOr<v1::StepReply> Step(const v1::StepRequest& request, bool* replayed = nullptr,
                                     const Caller* caller = nullptr);

  // NOT_FOUND also when !caller->CanManage(owner).
  absl::StatusOr<v1::SessionInfo> Get(const std::string& session_id,
                                      const Caller* caller = nullptr);
  // Every live session `caller` may manage (all when null), oldest first.
  std::vector<v1::SessionInfo> List(const Caller* caller = nullptr);
  // One page of List (AIP-158): at most request.page_size sessions (0 or
  // more than kMaxPageSize: kMaxPageSize), and fewer when the page would
  // not fit limits.max_message_bytes encoded, starting after the
  // session that request.page_token names. next_page_token is empty on the
  // last page. INVALID_ARGUMENT for a negative page_size or a token this
  // method did not make. A session created, closed or imported between two
  // pages is listed at most once.
  static constexpr int kMaxPageSize = 1000;
  absl::StatusOr<v1::ListSessionsResponse> ListPage(const v1::ListSessionsRequest& request,
                                                    const Caller* caller = nullptr);
  // The steps the session keeps (SessionManagerOptions::step_history) whose
  // seq is after `after_seq` (all of them with `all`), oldest first. NOT_FOUND
  // as for Get. Reads the session's history only, never waiting for a step in
  // progress. A page with capacity 0: no history is kept (step_history 0), or,
  // with a shared store, this replica holds no copy of the session (the
  // history is the replica's that steps it, and is not in the store).
  absl::StatusOr<StepHistory::Page> RecentSteps(const std::string& session_id, uint64_t after_seq,
                                                bool all = false, const Caller* caller = nullptr);
  // Bytes charged against max_session_memory_bytes by the live sessions.
  size_t charged_memory_bytes() const;
  // Session::Update; returns the session's info after the change. NOT_FOUND
  // also when `caller` may not steer the session.
  absl::StatusOr<v1::SessionInfo> Update(const v1::UpdateSessionRequest& request,
                                         const Caller* caller = nullptr);
  // Removes the session; a step running on it finishes first. NOT_FOUND if
  // unknown or when !caller->CanManage(owner).
  absl::Status Close(const std::string& session_id, const Caller* caller = nullptr);

  size_t size() const;

  // --- Persistence and migration (ExportSession / ImportSession, --state_dir).

  // The session's complete state, with its id, owner and creation time.
  // NOT_FOUND as for Get (`caller` must be able to manage it). With
  // `close_after` the session is closed under the same lock as the snapshot,
  // so no step lands between the two.
  absl::StatusOr<v1::SessionSnapshot> Export(const std::string& session_id, bool close_after,
                                             const Caller* caller = nullptr);
  // Installs a snapshot under its own id; the next Step continues it exactly
  // (a repeat of its last seq returns the cached reply). INVALID_ARGUMENT for
  // an id not of the NewSessionId form or a snapshot Session::Restore rejects
  // (format version, configuration validated as by Create, state size),
  // beyond the limits, or with a time that is not finite or not before the
  // year 10000; PERMISSION_DENIED when `caller` is set and is not the
  // snapshot's owner, unless it is an admin importing someone else's
  // snapshot (an admin may not import a snapshot naming itself as owner: the
  // owner field is not authenticated, and that would give it the steering);
  // ALREADY_EXISTS if the id is live and `caller` may manage that session
  // (or is null); RESOURCE_EXHAUSTED at the session limit or the memory
  // budget. An id that another principal's session holds is answered as an
  // unknown id, so that its existence is not revealed: the session is
  // installed for its owner alone (Entry::key), though not persisted. The
  // session keeps the snapshot's owner and creation time and counts as
  // active now.
  // `max_owner_sessions`: as for Create, for the snapshot's owner.
  absl::StatusOr<v1::SessionInfo> Import(const v1::SessionSnapshot& snapshot,
                                         const Caller* caller = nullptr,
                                         int max_owner_sessions = 0);
  // Snapshots (as Export) for the state directory: of every live session
  // when `all`, else of those created, imported, stepped (a replayed step
  // does not count) or updated since they were last returned here. Each is
  // the state after the session's last completed change: a step still
  // running is not waited for (it is in the next round).
  std::vector<v1::SessionSnapshot> SnapshotsToSave(bool all);
  // Whether `session_id` is live (no ownership check; for the state dir).
  bool Contains(const std::string& session_id) const;

  // One reaper pass: closes sessions idle for longer than idle_timeout (a
  // session busy in a Step is never idle). Returns how many were closed.
  int ReapIdle();

  // Stops and joins the reaper thread (idempotent). Sessions stay usable.
  void StopReaper();

  // A fresh id: 128 bits from the kernel CSPRNG (getrandom), as 32 lowercase
  // hex characters.
  static std::string NewSessionId();

 private:
  // What readers need of a session as of its last committed change.
  // Immutable once published.
  struct Published {
    // Changes only on Update: shared by the copies of the steps in between.
    // Without the path's segments and waypoints (the session keeps those in
    // its reference only): snapshots fill them in from `reference`, which is
    // immutable and so readable without the step lock.
    std::shared_ptr<const v1::CreateSessionRequest> create_request;
    std::shared_ptr<const control::Reference> reference;
    v1::SessionSnapshot state;  // Session::StateSnapshot()
    uint64_t changes = 1;       // changes so far (a replayed step is none)
  };

  struct Entry {
    Entry(std::string id, std::string owner, absl::Time created, size_t charge,
          size_t history_steps, std::string key = "")
        : id(std::move(id)),
          key(key.empty() ? this->id : std::move(key)),
          owner(std::move(owner)),
          created(created),
          history(history_steps > 0 ? std::make_unique<StepHistory>(history_steps) : nullptr),
          charge(charge) {}
    const std::string id;
    // Its key in sessions_: the id, except for a session imported by a
    // principal under an id that another principal's session holds
    // (ImportSession), keyed ShadowKey(id, owner). Such a session is found
    // by its owner only (admins see it in List) and is not written to the
    // state directory, whose file for the id belongs to the other session.
    const std::string key;
    bool shadow() const { return key != id; }
    // The principal that created the session (Caller::principal); immutable,
    // so readable without mu. Snapshots/exports must carry it.
    const std::string owner;
    const absl::Time created;
    // The recent steps (null: none kept); appended under mu after each fresh
    // step, read without it (it has its own lock).
    const std::unique_ptr<StepHistory> history;
    std::mutex mu;  // the step lock
    std::unique_ptr<Session> session ABSL_GUARDED_BY(mu);
    // Set when the session is removed, so a caller that looked the entry up
    // just before sees NOT_FOUND once it gets the lock.
    bool closed ABSL_GUARDED_BY(mu) = false;
    // The fencing epoch this replica holds the session at (shared store
    // only; 0 without one).
    uint64_t epoch ABSL_GUARDED_BY(mu) = 0;
    // Bytes charged against the memory budget; changes with a path Update
    // (under mu), set to 0 by Erase, which releases it.
    std::atomic<size_t> charge;

    // Taken after mu (never the other way) or alone, and only to copy or
    // replace the fields below: never held across a step.
    mutable std::mutex published_mu;
    // Null once the session is removed. Replaced (under mu too) after each
    // committed change.
    std::shared_ptr<const Published> published ABSL_GUARDED_BY(published_mu);
    absl::Time last_active ABSL_GUARDED_BY(published_mu);
    // How many changes SnapshotsToSave has handed out.
    uint64_t saved_changes ABSL_GUARDED_BY(published_mu) = 0;
  };

  // NOT_FOUND for an unknown id, and (same message) when `caller` is set and
  // `allowed(*caller, owner)` is false.
  absl::StatusOr<std::shared_ptr<Entry>> Find(const std::string& session_id,
                                              const Caller* caller = nullptr,
                                              bool (Caller::*allowed)(const std::string&)
                                                  const = &Caller::CanManage) const;
  // Requires entry.mu held and the session open: publishes its state after
  // a change (`request_changed`: also its create request), or for the first
  // time. `now` becomes its last-active time.
  // `state`: the session's StateSnapshot() when the caller has made it.
  void PublishLocked(Entry& entry, bool request_changed, absl::Time now,
                     std::optional<v1::SessionSnapshot> state = std::nullopt) const;
  // The published state of an open session, or null once it is removed.
  static std::shared_ptr<const Published> PublishedOf(const Entry& entry,
                                                      absl::Time* last_active = nullptr);
  v1::SessionInfo InfoOf(const Entry& entry, const Published& published,
                         absl::Time last_active) const;
  // Requires entry.mu held and the session open.
  v1::SessionSnapshot SnapshotLocked(const Entry& entry) const;
  // Marks the entry removed; requires entry.mu held.
  static void CloseLocked(Entry& entry);
  bool Erase(const std::shared_ptr<Entry>& entry);
  static std::string ShadowKey(const std::string& id, const std::string& owner);
  // RESOURCE_EXHAUSTED when `more` bytes would take the charged total over
  // the budget. Charge also adds them (atomically with the check), Release
  // gives them back. Lock-free: Update calls them under an entry's mutex.
  absl::Status CheckBudget(size_t more) const;
  // What a session made from `request` is charged: SessionMemoryCharge and
  // its step history.
  absl::StatusOr<size_t> ChargeFor(const v1::CreateSessionRequest& request) const;
  size_t HistoryCharge() const;
  absl::Status Charge(size_t more);
  void Release(size_t bytes);
  void ReaperLoop();

  // --- With a shared store (options_.shared_store).
  absl::Duration StoreTtl() const;
  // The entry of a session this replica does not hold, taken over from the
  // store (`caller` set: only if it may steer it). NOT_FOUND as Find.
  absl::StatusOr<std::shared_ptr<Entry>> Adopt(const std::string& session_id, const Caller* caller);
  // Find, or Adopt when this replica does not hold the session.
  absl::StatusOr<std::shared_ptr<Entry>> FindOrAdopt(const std::string& session_id,
                                                     const Caller* caller);
  // Writes the session's state (and, with `request_changed`, its request)
  // at the entry's epoch; requires entry.mu held. On failure the caller
  // must drop the entry (DropAfterStoreFailure, after unlocking mu).
  absl::Status SaveLocked(Entry& entry, const v1::SessionSnapshot& state, bool request_changed,
                          absl::Time now);
  // Removes a copy whose write failed, and maps the store's error to the
  // call's: UNAVAILABLE for a fenced write or an unreachable store (a
  // retry reloads the session), NOT_FOUND when it is gone.
  absl::Status DropAfterStoreFailure(const std::shared_ptr<Entry>& entry, const absl::Status& why);
  absl::StatusOr<v1::SessionInfo> StoredInfo(const StoredSummary& summary) const;
  // Step's and Update's work under the entry's lock. `dropped`: the entry
  // was closed before the lock was had (look it up again); `store_failure`:
  // the store refused the write (drop the entry: DropAfterStoreFailure).
  absl::StatusOr<v1::StepReply> StepEntry(Entry& entry, const v1::StepRequest& request,
                                          bool* replayed, bool* dropped,
                                          absl::Status* store_failure);
  absl::StatusOr<v1::SessionInfo> UpdateEntry(Entry& entry, const v1::UpdateSessionRequest& request,
                                              bool* dropped, absl::Status* store_failure);
  // A ListSessionsRequest's page, validated (ListPage's INVALID_ARGUMENTs).
  struct PageRequest {
    int size = kMaxPageSize;
    bool resume = false;  // after (after_created, after_id)
    absl::Time after_created;
    std::string after_id;
  };
  static absl::StatusOr<PageRequest> ParsePageRequest(const v1::ListSessionsRequest& request);
  absl::StatusOr<v1::ListSessionsResponse> ListPageFromStore(const PageRequest& page,
                                                             const Caller* caller);
  absl::StatusOr<v1::SessionSnapshot> ExportFromStore(const std::string& session_id,
                                                      bool close_after, const Caller* caller);
  absl::Status CloseInStore(const std::string& session_id, const Caller* caller);
  // NOT_FOUND unless `caller` (null: anyone) may manage the stored session.
  absl::Status CheckManagedInStore(const std::string& session_id, const Caller* caller);
  // Drops this replica's copy of a session removed from the store (if any;
  // another replica's goes at its next write, which finds the session gone).
  void ForgetLocalCopy(const std::string& session_id);
  void StoreEvent(SessionManagerOptions::StoreEvent event) const {
    if (options_.on_store_event) options_.on_store_event(event);
  }
  // Serialises takeovers of one id (striped by its hash): two calls that
  // find a session missing at once take it over once.
  static constexpr size_t kAdoptStripes = 32;
  std::array<std::mutex, kAdoptStripes> adopt_mu_;

  const SessionManagerOptions options_;

  mutable std::mutex map_mu_;
  absl::flat_hash_map<std::string, std::shared_ptr<Entry>> sessions_ ABSL_GUARDED_BY(map_mu_);
  std::atomic<size_t> charged_bytes_{0};
  // Live sessions per owner (principal quotas); owners with none are absent.
  absl::flat_hash_map<std::string, int> owner_sessions_ ABSL_GUARDED_BY(map_mu_);
  // RESOURCE_EXHAUSTED (a quota refusal) when `owner` has `max` (> 0) sessions.
  absl::Status CheckOwnerQuotaLocked(const std::string& owner, int max) const
      ABSL_EXCLUSIVE_LOCKS_REQUIRED(map_mu_);

  std::mutex reaper_mu_;
  std::condition_variable reaper_cv_;
  bool stop_reaper_ ABSL_GUARDED_BY(reaper_mu_) = false;
  std::thread reaper_;
};

}  // namespace shipctl

#endif  // SHIPCTL_SERVER_SERVICE_SESSION_MANAGER_H_
