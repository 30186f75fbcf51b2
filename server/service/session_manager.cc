#include "server/service/session_manager.h"

#include <sys/random.h>

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstdint>
#include <random>
#include <utility>

#include "absl/strings/ascii.h"
#include "absl/strings/escaping.h"
#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "config/config_convert.h"
#include "control/step_budget.h"

#include "server/service/quota.h"
#include "server/service/state_store.h"

namespace shipctl {
namespace {

constexpr size_t kIdBytes = 16;  // 128 bits

// Quoted for messages; ids come from clients, so bound and escape them.
std::string QuoteId(const std::string& id) {
  constexpr size_t kMax = 64;
  std::string shown = id.size() > kMax ? id.substr(0, kMax) + "..." : id;
  return absl::StrCat("\"", absl::CHexEscape(shown), "\"");
}

absl::Status NotFound(const std::string& id) {
  return absl::NotFoundError(absl::StrCat("session ", QuoteId(id), " not found"));
}

double UnixSeconds(absl::Time t) { return absl::ToDoubleSeconds(t - absl::UnixEpoch()); }

// 10000-01-01T00:00:00Z: later creation times are refused on import (they
// would show as inf, and overflow absl::Time on the next restore).
constexpr double kMaxUnixSeconds = 253402300800.0;

// A page token names the last session of the previous page by its place in
// List's order: "<created, ns since the epoch>:<id>", hex-encoded.
std::string PageToken(absl::Time created, const std::string& id) {
  return absl::BytesToHexString(absl::StrCat(absl::ToUnixNanos(created), ":", id));
}

bool ParsePageToken(const std::string& token, absl::Time* created, std::string* id) {
  if (token.size() % 2 != 0 || token.size() > 256) return false;
  for (char c : token) {
    if (!absl::ascii_isxdigit(static_cast<unsigned char>(c))) return false;
  }
  const std::string text = absl::HexStringToBytes(token);
  const size_t colon = text.find(':');
  if (colon == std::string::npos) return false;
  int64_t nanos = 0;
  if (!absl::SimpleAtoi(absl::string_view(text).substr(0, colon), &nanos)) return false;
  *created = absl::FromUnixNanos(nanos);
  *id = text.substr(colon + 1);
  return true;
}

bool ReapingEnabled(const SessionManagerOptions& options) {
  return options.idle_timeout > absl::ZeroDuration() &&
         options.idle_timeout != absl::InfiniteDuration();
}

// How long this process keeps a session nobody steps: the idle timeout; with
// a shared store, which expires sessions itself, its copy is dropped sooner
// (it is a cache of the store, and a session that moved to another replica
// must not hold this one's memory for long).
absl::Duration LocalIdleLimit(const SessionManagerOptions& options) {
  const absl::Duration idle =
      ReapingEnabled(options) ? options.idle_timeout : absl::InfiniteDuration();
  if (options.shared_store == nullptr) return idle;
  return std::min(idle, std::max(options.local_copy_idle, absl::Milliseconds(1)));
}

absl::Duration EffectiveReapInterval(const SessionManagerOptions& options) {
  if (options.reap_interval > absl::ZeroDuration()) return options.reap_interval;
  return std::clamp(LocalIdleLimit(options) / 4, absl::Milliseconds(10), absl::Seconds(10));
}

bool LocalReapingEnabled(const SessionManagerOptions& options) {
  return LocalIdleLimit(options) != absl::InfiniteDuration();
}

v1::SessionInfo MakeInfo(const std::string& id, const std::string& owner, absl::Time created,
                         const v1::CreateSessionRequest& request, const v1::SessionSnapshot& state,
                         absl::Time last_active) {
  v1::SessionInfo info;
  info.set_session_id(id);
  info.set_owner(owner);
  *info.mutable_effective_config() = request.config();
  info.set_label(request.label());
  info.set_last_seq(state.last_seq());
  info.set_last_t_s(state.last_t_s());
  info.set_steps(state.steps());
  info.set_created_unix_s(UnixSeconds(created));
  info.set_last_active_unix_s(UnixSeconds(last_active));
  return info;
}

// What a step changes of a session's SessionInfo (StoredSession::progress).
std::string ProgressBytes(const v1::SessionSnapshot& state, absl::Time last_active) {
  v1::SessionInfo progress;
  progress.set_last_seq(state.last_seq());
  progress.set_last_t_s(state.last_t_s());
  progress.set_steps(state.steps());
  progress.set_last_active_unix_s(UnixSeconds(last_active));
  return progress.SerializeAsString();
}

// The rest (StoredSession::info): what changes only at create and update.
std::string StaticInfoBytes(v1::SessionInfo info) {
  info.clear_last_seq();
  info.clear_last_t_s();
  info.clear_steps();
  info.clear_last_active_unix_s();
  return info.SerializeAsString();
}

// A snapshot (as Export returns it) from the store's parts.
absl::StatusOr<v1::SessionSnapshot> SnapshotOf(const StoredSession& stored) {
  v1::SessionSnapshot snap;
  if (!snap.ParseFromString(stored.state) ||
      !snap.mutable_create_request()->ParseFromString(stored.create_request)) {
    return absl::DataLossError(absl::StrCat("session ", QuoteId(stored.id),
                                            ": its state in the session store does not parse"));
  }
  snap.set_session_id(stored.id);
  snap.set_owner(stored.owner);
  snap.set_created_unix_s(static_cast<double>(stored.created_unix_ns) * 1e-9);
  return snap;
}

}  // namespace

absl::StatusOr<size_t> SessionManager::ChargeFor(const v1::CreateSessionRequest& request) const {
  absl::StatusOr<v1::ControllerConfig> config = EffectiveControllerConfig(request.config());
  if (!config.ok()) return config.status();
  return SessionMemoryCharge(request, *config) + HistoryCharge();
}

size_t SessionManager::HistoryCharge() const {
  return options_.step_history > 0 ? StepHistory::BytesFor(options_.step_history) : 0;
}

SessionManager::SessionManager(SessionManagerOptions options) : options_(std::move(options)) {
  if (options_.start_reaper && LocalReapingEnabled(options_)) {
    reaper_ = std::thread([this] { ReaperLoop(); });
  }
}

SessionManager::~SessionManager() { StopReaper(); }

std::string SessionManager::NewSessionId() {
  unsigned char bytes[kIdBytes];
  size_t got = 0;
  while (got < kIdBytes) {
    const ssize_t n = getrandom(bytes + got, kIdBytes - got, 0);
    if (n > 0) {
      got += static_cast<size_t>(n);
    } else if (n < 0 && errno != EINTR) {
      break;
    }
  }
  if (got < kIdBytes) {
    // No getrandom (very old kernel): std::random_device reads the same
    // kernel source (or RDRAND) on Linux.
    std::random_device rd;
    for (size_t i = 0; i < kIdBytes; i += 4) {
      const uint32_t word = rd();
      for (size_t j = 0; j < 4; ++j) bytes[i + j] = static_cast<unsigned char>(word >> (8 * j));
    }
  }
  return absl::BytesToHexString(absl::string_view(reinterpret_cast<const char*>(bytes), kIdBytes));
}

absl::Status SessionManager::CheckOwnerQuotaLocked(const std::string& owner, int max) const {
  if (max <= 0) return absl::OkStatus();
  auto it = owner_sessions_.find(owner);
  if (it == owner_sessions_.end() || it->second < max) return absl::OkStatus();
  return QuotaExceededError(absl::StrCat("principal ", QuoteId(owner), " owns ", it->second,
                                         " sessions, its quota; close one first"));
}

absl::StatusOr<v1::CreateSessionResponse> SessionManager::Create(
    const v1::CreateSessionRequest& request, const std::string& owner, int max_owner_sessions) {
  const auto limit_error = [this] {
    return absl::ResourceExhaustedError(
        absl::StrCat("session limit reached (", options_.max_sessions, " sessions)"));
  };
  {
    // Cheap early answer before building a controller; re-checked on insert.
    std::lock_guard<std::mutex> lock(map_mu_);
    if (sessions_.size() >= static_cast<size_t>(std::max(0, options_.max_sessions))) {
      return limit_error();
    }
    if (absl::Status s = CheckOwnerQuotaLocked(owner, max_owner_sessions); !s.ok()) return s;
  }
  if (absl::Status s = CheckCreateRequestSize(request, options_.limits); !s.ok()) return s;
  absl::StatusOr<size_t> charge = ChargeFor(request);
  if (!charge.ok()) return charge.status();
  if (absl::Status s = CheckBudget(*charge); !s.ok()) return s;
  absl::StatusOr<std::unique_ptr<Session>> session = Session::Create(request);
  if (!session.ok()) return session.status();
  if (options_.limits.max_message_bytes > 0) {
    // Refused now rather than failing with a reply too large for the
    // transport after a step was applied.
    v1::SessionSnapshot snap = (*session)->Snapshot(/*path_elements=*/false);
    snap.mutable_create_request()->clear_path();
    snap.set_owner(owner);
    if (absl::Status s = CheckRepliesFit(snap, options_.limits, request.path().ByteSizeLong());
        !s.ok()) {
      return s;
    }
  }

  const absl::Time now = options_.clock();
  v1::CreateSessionResponse response;
  *response.mutable_effective_config() = (*session)->effective_config();

  // With a shared store the session is there before anyone learns its id;
  // the id is then unique in the whole cluster (Insert refuses a taken one).
  std::string id;
  if (SharedSessionStore* store = options_.shared_store) {
    StoredSession stored;
    stored.owner = owner;
    stored.created_unix_ns = absl::ToUnixNanos(now);
    stored.epoch = 1;
    const v1::SessionSnapshot full = (*session)->Snapshot();
    stored.create_request = full.create_request().SerializeAsString();
    const v1::SessionSnapshot state = (*session)->StateSnapshot();
    stored.state = state.SerializeAsString();
    stored.progress = ProgressBytes(state, now);
    for (int attempt = 0;; ++attempt) {
      stored.id = NewSessionId();
      stored.info =
          StaticInfoBytes(MakeInfo(stored.id, owner, now, full.create_request(), state, now));
      const absl::Status s = store->Insert(stored, StoreTtl());
      if (s.ok()) break;
      if (s.code() != absl::StatusCode::kAlreadyExists || attempt >= 3) return s;
    }
    id = stored.id;
  }
  // Undoes the store's insert when the local one is refused after all.
  const auto unstore = [&](absl::Status s) {
    if (!id.empty()) options_.shared_store->Remove(id, /*epoch=*/1).IgnoreError();
    return s;
  };

  std::lock_guard<std::mutex> lock(map_mu_);
  if (sessions_.size() >= static_cast<size_t>(std::max(0, options_.max_sessions))) {
    return unstore(limit_error());
  }
  if (absl::Status s = CheckOwnerQuotaLocked(owner, max_owner_sessions); !s.ok()) {
    return unstore(s);
  }
  if (absl::Status s = Charge(*charge); !s.ok()) return unstore(s);
  if (id.empty()) {
    id = NewSessionId();
    while (sessions_.contains(id)) id = NewSessionId();
  }
  auto entry = std::make_shared<Entry>(id, owner, now, *charge, options_.step_history);
  {
    std::lock_guard<std::mutex> entry_lock(entry->mu);
    entry->session = *std::move(session);
    entry->epoch = options_.shared_store != nullptr ? 1 : 0;
    PublishLocked(*entry, /*request_changed=*/true, now);
  }
  sessions_.emplace(id, std::move(entry));
  ++owner_sessions_[owner];
  if (options_.on_active_sessions) options_.on_active_sessions(sessions_.size());
  response.set_session_id(std::move(id));
  return response;
}

absl::StatusOr<std::shared_ptr<SessionManager::Entry>> SessionManager::Find(
    const std::string& session_id, const Caller* caller,
    bool (Caller::*allowed)(const std::string&) const) const {
  std::lock_guard<std::mutex> lock(map_mu_);
  // Someone else's session answers exactly as an unknown id: its existence
  // is not revealed.
  auto it = sessions_.find(session_id);
  if (it != sessions_.end() && (caller == nullptr || (caller->*allowed)(it->second->owner))) {
    return it->second;
  }
  if (caller != nullptr) {
    // The caller's own session under an id someone else's session holds.
    auto shadow = sessions_.find(ShadowKey(session_id, caller->principal));
    if (shadow != sessions_.end() && (caller->*allowed)(shadow->second->owner)) {
      return shadow->second;
    }
  }
  return NotFound(session_id);
}

std::string SessionManager::ShadowKey(const std::string& id, const std::string& owner) {
  // Ids are hex, so no id-keyed entry has a '/'.
  return absl::StrCat(id, "/", owner);
}

absl::StatusOr<v1::StepReply> SessionManager::Step(const v1::StepRequest& request, bool* replayed,
                                                   const Caller* caller) {
  // With a shared store a copy found here may be being dropped (its write
  // was refused) by the call ahead of this one: then look again, which
  // takes the session over from the store.
  const int attempts = options_.shared_store != nullptr ? 3 : 1;
  for (int attempt = 1;; ++attempt) {
    absl::StatusOr<std::shared_ptr<Entry>> entry = FindOrAdopt(request.session_id(), caller);
    if (!entry.ok()) return entry.status();
    bool dropped = false;
    absl::Status store_failure;
    absl::StatusOr<v1::StepReply> reply =
        StepEntry(**entry, request, replayed, &dropped, &store_failure);
    if (dropped && attempt < attempts) continue;
    if (!store_failure.ok()) return DropAfterStoreFailure(*entry, store_failure);
    return reply;
  }
}

absl::StatusOr<v1::StepReply> SessionManager::StepEntry(Entry& e, const v1::StepRequest& request,
                                                        bool* replayed, bool* dropped,
                                                        absl::Status* store_failure) {
  absl::StatusOr<v1::StepReply> reply;
  bool replay = false;
  {
    std::lock_guard<std::mutex> lock(e.mu);
    if (e.closed) {
      *dropped = true;
      return NotFound(request.session_id());
    }
    replay = e.session->has_stepped() && request.seq() == e.session->last_seq();
    // The wait for the lock may have outlasted the caller (a long step
    // before this one): then do not start one for nobody.
    if (const control::StepBudget* budget = control::StepBudget::Current();
        !replay && budget != nullptr && budget->Exhausted()) {
      return absl::DeadlineExceededError(
          "the step's caller went away or its deadline passed before the step could start; not "
          "run");
    }
    reply = e.session->Step(request);
    if (!reply.ok()) {
      // A refusal (time going backwards, a jump too far ahead, an old seq)
      // judged against a copy that another replica has since advanced would
      // be wrong: answer it only while this replica still holds the
      // session; otherwise drop the copy (UNAVAILABLE: the retry reloads it).
      if (options_.shared_store != nullptr) {
        absl::StatusOr<uint64_t> epoch = options_.shared_store->Epoch(e.id);
        if (!epoch.ok() || *epoch != e.epoch) {
          *store_failure = epoch.ok() ? absl::AbortedError(absl::StrCat(
                                            "session ", QuoteId(e.id), " was taken over (epoch ",
                                            *epoch, ", this replica held ", e.epoch, ")"))
                                      : epoch.status();
          CloseLocked(e);
        }
      }
      return reply.status();
    }
    const absl::Time now = options_.clock();
    if (replay) {
      // Nothing changed, and the store already has this state.
      std::lock_guard<std::mutex> published(e.published_mu);
      e.last_active = now;
    } else if (options_.shared_store != nullptr) {
      // In the store before the reply leaves: a replica that takes the
      // session over after this continues from here.
      v1::SessionSnapshot state = e.session->StateSnapshot();
      *store_failure = SaveLocked(e, state, /*request_changed=*/false, now);
      if (store_failure->ok()) {
        PublishLocked(e, /*request_changed=*/false, now, std::move(state));
      } else {
        CloseLocked(e);
      }
    } else {
      PublishLocked(e, /*request_changed=*/false, now);
    }
    if (!replay && store_failure->ok() && e.history != nullptr) {
      e.history->Append(MakeStepRecord(request, *reply, e.session->effective_config().bounds()));
    }
  }
  if (!store_failure->ok()) return *store_failure;
  reply->set_session_id(e.id);
  if (replayed != nullptr) *replayed = replay;
  return reply;
}

void SessionManager::PublishLocked(Entry& entry, bool request_changed, absl::Time now,
                                   std::optional<v1::SessionSnapshot> state) const {
  std::shared_ptr<const Published> previous = PublishedOf(entry);
  auto next = std::make_shared<Published>();
  next->create_request =
      request_changed || previous == nullptr
          ? std::make_shared<const v1::CreateSessionRequest>(entry.session->create_request())
          : previous->create_request;
  next->reference =
      request_changed || previous == nullptr ? entry.session->reference() : previous->reference;
  next->state = state.has_value() ? *std::move(state) : entry.session->StateSnapshot();
  next->changes = previous == nullptr ? 1 : previous->changes + 1;
  std::lock_guard<std::mutex> lock(entry.published_mu);
  entry.published = std::move(next);
  entry.last_active = now;
}

std::shared_ptr<const SessionManager::Published> SessionManager::PublishedOf(
    const Entry& entry, absl::Time* last_active) {
  std::lock_guard<std::mutex> lock(entry.published_mu);
  if (last_active != nullptr) *last_active = entry.last_active;
  return entry.published;
}

void SessionManager::CloseLocked(Entry& entry) {
  entry.closed = true;
  entry.session.reset();
  std::lock_guard<std::mutex> lock(entry.published_mu);
  entry.published.reset();
}

v1::SessionInfo SessionManager::InfoOf(const Entry& entry, const Published& published,
                                       absl::Time last_active) const {
  return MakeInfo(entry.id, entry.owner, entry.created, *published.create_request, published.state,
                  last_active);
}

absl::StatusOr<v1::SessionInfo> SessionManager::Get(const std::string& session_id,
                                                    const Caller* caller) {
  if (SharedSessionStore* store = options_.shared_store) {
    if (!IsValidSessionId(session_id)) return NotFound(session_id);
    absl::StatusOr<StoredSummary> summary = store->Summary(session_id);
    if (summary.status().code() == absl::StatusCode::kNotFound) return NotFound(session_id);
    if (!summary.ok()) return summary.status();
    if (caller != nullptr && !caller->CanManage(summary->owner)) return NotFound(session_id);
    return StoredInfo(*summary);
  }
  absl::StatusOr<std::shared_ptr<Entry>> entry = Find(session_id, caller);
  if (!entry.ok()) return entry.status();
  absl::Time last_active;
  const std::shared_ptr<const Published> published = PublishedOf(**entry, &last_active);
  if (published == nullptr) return NotFound(session_id);
  return InfoOf(**entry, *published, last_active);
}

std::vector<v1::SessionInfo> SessionManager::List(const Caller* caller) {
  if (options_.shared_store != nullptr) {
    // Every page (a store error ends the list where it happened).
    std::vector<v1::SessionInfo> infos;
    v1::ListSessionsRequest request;
    do {
      absl::StatusOr<v1::ListSessionsResponse> page = ListPage(request, caller);
      if (!page.ok()) break;
      for (v1::SessionInfo& info : *page->mutable_sessions()) infos.push_back(std::move(info));
      request.set_page_token(page->next_page_token());
    } while (!request.page_token().empty());
    return infos;
  }
  std::vector<std::shared_ptr<Entry>> entries;
  {
    std::lock_guard<std::mutex> lock(map_mu_);
    entries.reserve(sessions_.size());
    for (const auto& [id, entry] : sessions_) {
      if (caller == nullptr || caller->CanManage(entry->owner)) entries.push_back(entry);
    }
  }
  std::sort(entries.begin(), entries.end(), [](const auto& a, const auto& b) {
    return a->created != b->created ? a->created < b->created : a->id < b->id;
  });
  std::vector<v1::SessionInfo> infos;
  infos.reserve(entries.size());
  for (const auto& entry : entries) {
    absl::Time last_active;
    const std::shared_ptr<const Published> published = PublishedOf(*entry, &last_active);
    if (published != nullptr) infos.push_back(InfoOf(*entry, *published, last_active));
  }
  return infos;
}

absl::StatusOr<SessionManager::PageRequest> SessionManager::ParsePageRequest(
    const v1::ListSessionsRequest& request) {
  if (request.page_size() < 0) return absl::InvalidArgumentError("page_size must be >= 0");
  PageRequest page;
  page.size = request.page_size() == 0 || request.page_size() > kMaxPageSize ? kMaxPageSize
                                                                             : request.page_size();
  page.resume = !request.page_token().empty();
  if (page.resume && !ParsePageToken(request.page_token(), &page.after_created, &page.after_id)) {
    return absl::InvalidArgumentError("page_token is not one ListSessions returned");
  }
  return page;
}

absl::StatusOr<v1::ListSessionsResponse> SessionManager::ListPage(
    const v1::ListSessionsRequest& request, const Caller* caller) {
  const size_t max_bytes =
      static_cast<size_t>(std::max<int64_t>(options_.limits.max_message_bytes, 0));
  absl::StatusOr<PageRequest> parsed = ParsePageRequest(request);
  if (!parsed.ok()) return parsed.status();
  if (options_.shared_store != nullptr) return ListPageFromStore(*parsed, caller);
  const int page_size = parsed->size;
  const bool resume = parsed->resume;
  const absl::Time after_created = parsed->after_created;
  const std::string& after_id = parsed->after_id;
  std::vector<std::shared_ptr<Entry>> entries;
  {
    std::lock_guard<std::mutex> lock(map_mu_);
    for (const auto& [id, entry] : sessions_) {
      if (caller != nullptr && !caller->CanManage(entry->owner)) continue;
      if (resume && (entry->created < after_created ||
                     (entry->created == after_created && entry->id <= after_id))) {
        continue;
      }
      entries.push_back(entry);
    }
  }
  std::sort(entries.begin(), entries.end(), [](const auto& a, const auto& b) {
    return a->created != b->created ? a->created < b->created : a->id < b->id;
  });
  v1::ListSessionsResponse response;
  // Room for next_page_token (its field tag, length and at most 128 bytes).
  constexpr size_t kTokenRoom = 160;
  size_t bytes = kTokenRoom;
  const Entry* last = nullptr;
  bool more = false;
  for (const auto& entry : entries) {
    // The published state: a running step holds the step lock.
    absl::Time last_active;
    const std::shared_ptr<const Published> published = PublishedOf(*entry, &last_active);
    if (published == nullptr) continue;
    if (response.sessions_size() >= page_size) {
      more = true;
      break;
    }
    v1::SessionInfo info = InfoOf(*entry, *published, last_active);
    const size_t size = info.ByteSizeLong();
    // Tag and length prefix of the repeated field: at most 1 + 5 bytes.
    if (max_bytes > 0 && response.sessions_size() > 0 && bytes + size + 6 > max_bytes) {
      more = true;
      break;
    }
    bytes += size + 6;
    *response.add_sessions() = std::move(info);
    last = entry.get();
  }
  if (more && last != nullptr) response.set_next_page_token(PageToken(last->created, last->id));
  return response;
}

absl::StatusOr<v1::SessionInfo> SessionManager::Update(const v1::UpdateSessionRequest& request,
                                                       const Caller* caller) {
  const int attempts = options_.shared_store != nullptr ? 3 : 1;  // as Step
  for (int attempt = 1;; ++attempt) {
    absl::StatusOr<std::shared_ptr<Entry>> entry = FindOrAdopt(request.session_id(), caller);
    if (!entry.ok()) return entry.status();
    bool dropped = false;
    absl::Status store_failure;
    absl::StatusOr<v1::SessionInfo> info = UpdateEntry(**entry, request, &dropped, &store_failure);
    if (dropped && attempt < attempts) continue;
    if (!store_failure.ok()) return DropAfterStoreFailure(*entry, store_failure);
    return info;
  }
}

absl::StatusOr<v1::SessionInfo> SessionManager::UpdateEntry(Entry& e,
                                                            const v1::UpdateSessionRequest& request,
                                                            bool* dropped,
                                                            absl::Status* store_failure) {
  std::lock_guard<std::mutex> lock(e.mu);
  if (e.closed) {
    *dropped = true;
    return NotFound(request.session_id());
  }
  size_t new_charge = 0;
  if (request.update_path()) {
    if (absl::Status s = CheckPathSize(request.path(), options_.limits); !s.ok()) return s;
    // The session as it would be with the new path: its largest export and
    // its charge (without copying either path).
    v1::SessionSnapshot next = e.session->Snapshot(/*path_elements=*/false);
    next.mutable_create_request()->clear_path();
    const size_t path_bytes = request.path().ByteSizeLong();
    if (absl::Status s = CheckRepliesFit(next, options_.limits, path_bytes); !s.ok()) return s;
    new_charge = SessionMemoryCharge(next.create_request().ByteSizeLong() + path_bytes + 6,
                                     e.session->effective_config()) +
                 HistoryCharge();
  }
  // A growing charge is reserved before the change, a shrinking one given
  // back after it; a Close racing with this (Erase zeroes e.charge and
  // releases what it held) leaves nothing charged.
  size_t old_charge = e.charge.load();
  const size_t growth = new_charge > old_charge ? new_charge - old_charge : 0;
  if (request.update_path() && growth > 0) {
    if (absl::Status s = Charge(growth); !s.ok()) return s;
  }
  if (absl::Status s = e.session->Update(request); !s.ok()) {
    Release(growth);
    return s;
  }
  if (request.update_path()) {
    if (e.charge.compare_exchange_strong(old_charge, new_charge)) {
      if (new_charge < old_charge) Release(old_charge - new_charge);
    } else {
      Release(growth);
    }
  }
  const absl::Time now = options_.clock();
  if (options_.shared_store != nullptr) {
    v1::SessionSnapshot state = e.session->StateSnapshot();
    *store_failure = SaveLocked(e, state, /*request_changed=*/true, now);
    if (!store_failure->ok()) {
      CloseLocked(e);
      return *store_failure;
    }
    PublishLocked(e, /*request_changed=*/true, now, std::move(state));
  } else {
    PublishLocked(e, /*request_changed=*/true, now);
  }
  return InfoOf(e, *PublishedOf(e), now);
}

bool SessionManager::Erase(const std::shared_ptr<Entry>& entry) {
  std::lock_guard<std::mutex> lock(map_mu_);
  auto it = sessions_.find(entry->key);
  if (it == sessions_.end() || it->second != entry) return false;
  Release(entry->charge.exchange(0));
  sessions_.erase(it);
  if (auto owned = owner_sessions_.find(entry->owner);
      owned != owner_sessions_.end() && --owned->second <= 0) {
    owner_sessions_.erase(owned);
  }
  if (options_.on_active_sessions) options_.on_active_sessions(sessions_.size());
  return true;
}

absl::Status SessionManager::Close(const std::string& session_id, const Caller* caller) {
  if (options_.shared_store != nullptr) return CloseInStore(session_id, caller);
  absl::StatusOr<std::shared_ptr<Entry>> entry = Find(session_id, caller);
  if (!entry.ok()) return entry.status();
  if (!Erase(*entry)) return NotFound(session_id);
  // Waits for a step in progress, then frees the controller.
  {
    std::lock_guard<std::mutex> lock((*entry)->mu);
    CloseLocked(**entry);
  }
  if (options_.on_session_removed && !(*entry)->shadow()) options_.on_session_removed(session_id);
  return absl::OkStatus();
}

absl::StatusOr<StepHistory::Page> SessionManager::RecentSteps(const std::string& session_id,
                                                              uint64_t after_seq, bool all,
                                                              const Caller* caller) {
  absl::StatusOr<std::shared_ptr<Entry>> entry = Find(session_id, caller);
  if (!entry.ok()) {
    // With a shared store the session may live on another replica: then it
    // exists (and `caller` may see it) but has no history here.
    if (options_.shared_store == nullptr || entry.status().code() != absl::StatusCode::kNotFound) {
      return entry.status();
    }
    if (absl::StatusOr<v1::SessionInfo> info = Get(session_id, caller); !info.ok()) {
      return info.status();
    }
    return StepHistory::Page{};
  }
  if (PublishedOf(**entry) == nullptr) return NotFound(session_id);  // closed meanwhile
  if ((*entry)->history == nullptr) return StepHistory::Page{};
  return (*entry)->history->After(after_seq, all);
}

size_t SessionManager::size() const {
  std::lock_guard<std::mutex> lock(map_mu_);
  return sessions_.size();
}

size_t SessionManager::charged_memory_bytes() const { return charged_bytes_.load(); }

namespace {
bool Fits(size_t charged, size_t more, size_t budget) {
  return budget == 0 || (more <= budget && charged <= budget - more);
}
}  // namespace

absl::Status SessionManager::CheckBudget(size_t more) const {
  const size_t budget = options_.max_session_memory_bytes;
  const size_t charged = charged_bytes_.load();
  if (Fits(charged, more, budget)) return absl::OkStatus();
  constexpr double kMiB = 1024.0 * 1024.0;
  return absl::ResourceExhaustedError(absl::StrFormat(
      "server memory budget reached: sessions hold %.1f of %.1f MiB and this one needs %.1f MiB "
      "(--max_session_memory_mb); close sessions or retry later",
      static_cast<double>(charged) / kMiB, static_cast<double>(budget) / kMiB,
      static_cast<double>(more) / kMiB));
}

absl::Status SessionManager::Charge(size_t more) {
  size_t charged = charged_bytes_.load();
  do {
    if (!Fits(charged, more, options_.max_session_memory_bytes)) return CheckBudget(more);
  } while (!charged_bytes_.compare_exchange_weak(charged, charged + more));
  return absl::OkStatus();
}

void SessionManager::Release(size_t bytes) {
  if (bytes > 0) charged_bytes_.fetch_sub(bytes);
}

int SessionManager::ReapIdle() {
  if (!LocalReapingEnabled(options_)) return 0;
  const absl::Duration limit = LocalIdleLimit(options_);
  // With a shared store this only forgets copies: the session stays in the
  // store (which expires it on its own clock), so it is not "reaped".
  const bool forget_only = options_.shared_store != nullptr;
  std::vector<std::shared_ptr<Entry>> entries;
  {
    std::lock_guard<std::mutex> lock(map_mu_);
    entries.reserve(sessions_.size());
    for (const auto& [id, entry] : sessions_) entries.push_back(entry);
  }
  const absl::Time now = options_.clock();
  int reaped = 0;
  for (const auto& entry : entries) {
    // A locked session is busy (stepping), hence not idle: skip, don't wait.
    if (!entry->mu.try_lock()) continue;
    absl::Time last_active;
    PublishedOf(*entry, &last_active);
    const bool idle = !entry->closed && now - last_active > limit;
    if (idle) CloseLocked(*entry);
    entry->mu.unlock();
    if (idle && forget_only) {
      Erase(entry);
      continue;
    }
    if (idle && Erase(entry)) {
      ++reaped;
      if (options_.on_session_reaped) options_.on_session_reaped();
      if (options_.on_session_removed && !entry->shadow()) options_.on_session_removed(entry->id);
    }
  }
  return reaped;
}

v1::SessionSnapshot SessionManager::SnapshotLocked(const Entry& entry) const {
  v1::SessionSnapshot snap = entry.session->Snapshot();
  snap.set_session_id(entry.id);
  snap.set_owner(entry.owner);
  snap.set_created_unix_s(UnixSeconds(entry.created));
  return snap;
}

absl::StatusOr<v1::SessionSnapshot> SessionManager::Export(const std::string& session_id,
                                                           bool close_after, const Caller* caller) {
  if (options_.shared_store != nullptr) return ExportFromStore(session_id, close_after, caller);
  absl::StatusOr<std::shared_ptr<Entry>> entry = Find(session_id, caller);
  if (!entry.ok()) return entry.status();
  v1::SessionSnapshot snap;
  {
    std::lock_guard<std::mutex> lock((*entry)->mu);
    if ((*entry)->closed) return NotFound(session_id);
    snap = SnapshotLocked(**entry);
    if (!close_after) return snap;
    CloseLocked(**entry);
  }
  // A concurrent Close may have erased it first; then that Close reports it.
  if (Erase(*entry) && options_.on_session_removed && !(*entry)->shadow()) {
    options_.on_session_removed(session_id);
  }
  return snap;
}

absl::StatusOr<v1::SessionInfo> SessionManager::Import(const v1::SessionSnapshot& snapshot,
                                                       const Caller* caller,
                                                       int max_owner_sessions) {
  const std::string& id = snapshot.session_id();
  if (!IsValidSessionId(id)) {
    return absl::InvalidArgumentError(
        absl::StrCat("snapshot session_id ", QuoteId(id), " is not 32 lowercase hex characters"));
  }
  if (caller != nullptr && !caller->admin && caller->principal != snapshot.owner()) {
    return absl::PermissionDeniedError(
        "snapshot is owned by another principal; only its owner or an admin may import it");
  }
  if (caller != nullptr && caller->admin && caller->principal == snapshot.owner()) {
    // The owner field is not authenticated: an admin that could import a
    // snapshot naming itself would take over the steering of any session it
    // exported. Admins migrate other principals' sessions only.
    return absl::PermissionDeniedError(
        "an admin may not import a snapshot that names the admin itself as owner "
        "(admins move other principals' sessions; import your own with a non-admin token)");
  }
  if (!std::isfinite(snapshot.created_unix_s()) || snapshot.created_unix_s() < 0 ||
      snapshot.created_unix_s() >= kMaxUnixSeconds) {
    return absl::InvalidArgumentError(
        "snapshot created_unix_s is not a finite time >= 0 before the year 10000");
  }
  if (absl::Status s = CheckCreateRequestSize(snapshot.create_request(), options_.limits);
      !s.ok()) {
    return s;
  }
  if (absl::Status s = CheckRepliesFit(snapshot, options_.limits); !s.ok()) return s;
  absl::StatusOr<size_t> charge = ChargeFor(snapshot.create_request());
  if (!charge.ok()) return charge.status();
  if (absl::Status s = CheckBudget(*charge); !s.ok()) return s;
  if (snapshot.has_stepped() && !std::isfinite(snapshot.last_t_s())) {
    return absl::InvalidArgumentError("snapshot last_t_s is not finite");
  }
  absl::StatusOr<std::unique_ptr<Session>> session = Session::Restore(snapshot);
  if (!session.ok()) return session.status();

  const absl::Time now = options_.clock();
  const absl::Time created = snapshot.created_unix_s() > 0
                                 ? absl::UnixEpoch() + absl::Seconds(snapshot.created_unix_s())
                                 : now;
  if (SharedSessionStore* store = options_.shared_store) {
    // Into the store only: the replica that the session's calls reach takes
    // it from there. An id that is taken is ALREADY_EXISTS whoever owns it
    // (the store has one session per id; the id is 128 random bits that
    // only a holder of the snapshot knows).
    const v1::SessionSnapshot state = (*session)->StateSnapshot();
    StoredSession stored;
    stored.id = id;
    stored.owner = snapshot.owner();
    stored.created_unix_ns = absl::ToUnixNanos(created);
    stored.epoch = 1;
    stored.create_request = (*session)->Snapshot().create_request().SerializeAsString();
    stored.state = state.SerializeAsString();
    v1::SessionInfo info =
        MakeInfo(id, snapshot.owner(), created, (*session)->create_request(), state, now);
    stored.info = StaticInfoBytes(info);
    stored.progress = ProgressBytes(state, now);
    if (absl::Status s = store->Insert(stored, StoreTtl()); !s.ok()) {
      if (s.code() == absl::StatusCode::kAlreadyExists) {
        return absl::AlreadyExistsError(absl::StrCat("session ", QuoteId(id), " already exists"));
      }
      return s;
    }
    return info;
  }
  std::lock_guard<std::mutex> lock(map_mu_);
  const auto exists = [&] {
    return absl::AlreadyExistsError(absl::StrCat("session ", QuoteId(id), " already exists"));
  };
  std::string key = id;
  const std::string shadow_key = ShadowKey(id, snapshot.owner());
  if (auto it = sessions_.find(id); it != sessions_.end()) {
    if (caller == nullptr || caller->CanManage(it->second->owner)) return exists();
    key = shadow_key;
  }
  if (sessions_.contains(shadow_key)) return exists();
  if (sessions_.size() >= static_cast<size_t>(std::max(0, options_.max_sessions))) {
    return absl::ResourceExhaustedError(
        absl::StrCat("session limit reached (", options_.max_sessions, " sessions)"));
  }
  if (absl::Status s = CheckOwnerQuotaLocked(snapshot.owner(), max_owner_sessions); !s.ok()) {
    return s;
  }
  if (absl::Status s = Charge(*charge); !s.ok()) return s;
  auto entry =
      std::make_shared<Entry>(id, snapshot.owner(), created, *charge, options_.step_history, key);
  v1::SessionInfo info;
  {
    std::lock_guard<std::mutex> entry_lock(entry->mu);
    entry->session = *std::move(session);
    PublishLocked(*entry, /*request_changed=*/true, now);
    info = InfoOf(*entry, *PublishedOf(*entry), now);
  }
  sessions_.emplace(key, std::move(entry));
  ++owner_sessions_[snapshot.owner()];
  if (options_.on_active_sessions) options_.on_active_sessions(sessions_.size());
  return info;
}

bool SessionManager::Contains(const std::string& session_id) const {
  std::lock_guard<std::mutex> lock(map_mu_);
  return sessions_.contains(session_id);
}

std::vector<v1::SessionSnapshot> SessionManager::SnapshotsToSave(bool all) {
  std::vector<std::shared_ptr<Entry>> entries;
  {
    std::lock_guard<std::mutex> lock(map_mu_);
    entries.reserve(sessions_.size());
    for (const auto& [id, entry] : sessions_) entries.push_back(entry);
  }
  std::vector<v1::SessionSnapshot> out;
  for (const auto& entry : entries) {
    // A shadow session is not written: the file for its id belongs to the
    // other session.
    if (entry->shadow()) continue;
    // The published copy, not the session: a step in progress holds the
    // step lock for as long as it computes.
    std::shared_ptr<const Published> published;
    {
      std::lock_guard<std::mutex> lock(entry->published_mu);
      if (entry->published == nullptr) continue;
      if (!all && entry->published->changes == entry->saved_changes) continue;
      published = entry->published;
      entry->saved_changes = published->changes;
    }
    v1::SessionSnapshot& snap = out.emplace_back(published->state);
    *snap.mutable_create_request() = *published->create_request;
    FillPathElements(published->reference.get(), snap.mutable_create_request()->mutable_path());
    snap.set_session_id(entry->id);
    snap.set_owner(entry->owner);
    snap.set_created_unix_s(UnixSeconds(entry->created));
  }
  return out;
}

// ---------------------------------------------------------------------------
// With a shared store.

absl::Duration SessionManager::StoreTtl() const {
  return ReapingEnabled(options_) ? options_.idle_timeout : absl::InfiniteDuration();
}

absl::StatusOr<std::shared_ptr<SessionManager::Entry>> SessionManager::FindOrAdopt(
    const std::string& session_id, const Caller* caller) {
  absl::StatusOr<std::shared_ptr<Entry>> entry = Find(session_id, caller, &Caller::CanSteer);
  if (entry.ok() || options_.shared_store == nullptr ||
      entry.status().code() != absl::StatusCode::kNotFound) {
    return entry;
  }
  return Adopt(session_id, caller);
}

absl::StatusOr<std::shared_ptr<SessionManager::Entry>> SessionManager::Adopt(
    const std::string& session_id, const Caller* caller) {
  // Only ids of our form can be in the store; anything else is unknown
  // without a round trip.
  if (!IsValidSessionId(session_id)) return NotFound(session_id);
  std::lock_guard<std::mutex> stripe(
      adopt_mu_[std::hash<std::string>{}(session_id) % kAdoptStripes]);
  // Another call may have taken it over while this one waited.
  if (absl::StatusOr<std::shared_ptr<Entry>> entry = Find(session_id, caller, &Caller::CanSteer);
      entry.ok()) {
    return entry;
  }
  {
    std::lock_guard<std::mutex> lock(map_mu_);
    if (sessions_.size() >= static_cast<size_t>(std::max(0, options_.max_sessions))) {
      return absl::ResourceExhaustedError(absl::StrCat(
          "session limit reached (", options_.max_sessions, " sessions on this replica)"));
    }
  }
  absl::StatusOr<StoredSession> stored =
      options_.shared_store->Claim(session_id, options_.replica_id, StoreTtl(),
                                   caller != nullptr ? &caller->principal : nullptr);
  if (stored.status().code() == absl::StatusCode::kNotFound) return NotFound(session_id);
  if (!stored.ok()) return stored.status();
  absl::StatusOr<v1::SessionSnapshot> snap = SnapshotOf(*stored);
  if (!snap.ok()) return snap.status();
  absl::StatusOr<size_t> charge = ChargeFor(snap->create_request());
  if (!charge.ok()) return charge.status();
  absl::StatusOr<std::unique_ptr<Session>> session = Session::Restore(*snap);
  if (!session.ok()) {
    return absl::DataLossError(absl::StrCat(
        "session ", QuoteId(session_id),
        ": its state in the session store does not restore: ", session.status().message()));
  }
  const absl::Time now = options_.clock();
  auto entry = std::make_shared<Entry>(session_id, stored->owner,
                                       absl::FromUnixNanos(stored->created_unix_ns), *charge,
                                       options_.step_history);
  {
    std::lock_guard<std::mutex> entry_lock(entry->mu);
    entry->session = *std::move(session);
    entry->epoch = stored->epoch;
    PublishLocked(*entry, /*request_changed=*/true, now);
  }
  {
    std::lock_guard<std::mutex> lock(map_mu_);
    if (absl::Status s = Charge(*charge); !s.ok()) return s;
    sessions_.emplace(session_id, entry);
    ++owner_sessions_[entry->owner];
    if (options_.on_active_sessions) options_.on_active_sessions(sessions_.size());
  }
  StoreEvent(SessionManagerOptions::StoreEvent::kTakeover);
  return entry;
}

absl::Status SessionManager::SaveLocked(Entry& entry, const v1::SessionSnapshot& state,
                                        bool request_changed, absl::Time now) {
  StoredUpdate update;
  update.state = state.SerializeAsString();
  update.progress = ProgressBytes(state, now);
  if (request_changed) {
    const v1::CreateSessionRequest& request = entry.session->create_request();
    update.info =
        StaticInfoBytes(MakeInfo(entry.id, entry.owner, entry.created, request, state, now));
    v1::CreateSessionRequest full = request;
    FillPathElements(entry.session->reference().get(), full.mutable_path());
    update.create_request = full.SerializeAsString();
  }
  return options_.shared_store->Save(entry.id, entry.epoch, update, StoreTtl());
}

absl::Status SessionManager::DropAfterStoreFailure(const std::shared_ptr<Entry>& entry,
                                                   const absl::Status& why) {
  Erase(entry);
  switch (why.code()) {
    case absl::StatusCode::kAborted:
      StoreEvent(SessionManagerOptions::StoreEvent::kFenced);
      // Retryable: the proxy's next attempt reaches the replica that holds
      // the session now (or one that takes it over from the store), which
      // answers this very seq.
      return absl::UnavailableError(absl::StrCat("session ", QuoteId(entry->id),
                                                 " moved to another replica; retry (",
                                                 why.message(), ")"));
    case absl::StatusCode::kNotFound:
      StoreEvent(SessionManagerOptions::StoreEvent::kGone);
      return NotFound(entry->id);
    default:
      StoreEvent(SessionManagerOptions::StoreEvent::kStoreError);
      return absl::UnavailableError(absl::StrCat(
          "the session's new state could not be stored, so it was not applied; retry (",
          why.message(), ")"));
  }
}

absl::StatusOr<v1::SessionInfo> SessionManager::StoredInfo(const StoredSummary& summary) const {
  v1::SessionInfo info;
  v1::SessionInfo progress;
  if (!info.ParseFromString(summary.info) || !progress.ParseFromString(summary.progress)) {
    return absl::DataLossError(absl::StrCat("session ", QuoteId(summary.id),
                                            ": its info in the session store does not parse"));
  }
  info.MergeFrom(progress);
  return info;
}

absl::StatusOr<v1::ListSessionsResponse> SessionManager::ListPageFromStore(const PageRequest& page,
                                                                           const Caller* caller) {
  const size_t max_bytes =
      static_cast<size_t>(std::max<int64_t>(options_.limits.max_message_bytes, 0));
  const int page_size = page.size;
  int64_t cursor_ns = page.resume ? absl::ToUnixNanos(page.after_created) : 0;
  std::string cursor_id = page.resume ? page.after_id : "";
  v1::ListSessionsResponse response;
  constexpr size_t kTokenRoom = 160;  // as ListPage
  size_t bytes = kTokenRoom;
  int64_t last_ns = 0;
  std::string last_id;
  bool more = false;
  while (!more) {
    absl::StatusOr<std::vector<StoredSummary>> batch =
        options_.shared_store->List(cursor_ns, cursor_id, page_size + 1);
    if (!batch.ok()) return batch.status();
    for (const StoredSummary& summary : *batch) {
      cursor_ns = summary.created_unix_ns;
      cursor_id = summary.id;
      if (caller != nullptr && !caller->CanManage(summary.owner)) continue;
      if (response.sessions_size() >= page_size) {
        more = true;
        break;
      }
      absl::StatusOr<v1::SessionInfo> info = StoredInfo(summary);
      // An entry whose info does not parse is left out rather than failing
      // the whole page.
      if (!info.ok()) continue;
      const size_t size = info->ByteSizeLong();
      if (max_bytes > 0 && response.sessions_size() > 0 && bytes + size + 6 > max_bytes) {
        more = true;
        break;
      }
      bytes += size + 6;
      *response.add_sessions() = *std::move(info);
      last_ns = summary.created_unix_ns;
      last_id = summary.id;
    }
    if (batch->size() < static_cast<size_t>(page_size + 1)) break;  // the end
  }
  if (more && !last_id.empty()) {
    response.set_next_page_token(PageToken(absl::FromUnixNanos(last_ns), last_id));
  }
  return response;
}

absl::Status SessionManager::CheckManagedInStore(const std::string& session_id,
                                                 const Caller* caller) {
  if (caller == nullptr) return absl::OkStatus();
  absl::StatusOr<StoredSummary> summary = options_.shared_store->Summary(session_id);
  if (summary.status().code() == absl::StatusCode::kNotFound) return NotFound(session_id);
  if (!summary.ok()) return summary.status();
  if (!caller->CanManage(summary->owner)) return NotFound(session_id);
  return absl::OkStatus();
}

void SessionManager::ForgetLocalCopy(const std::string& session_id) {
  absl::StatusOr<std::shared_ptr<Entry>> entry = Find(session_id);
  if (!entry.ok() || !Erase(*entry)) return;
  std::lock_guard<std::mutex> lock((*entry)->mu);
  CloseLocked(**entry);
}

absl::Status SessionManager::CloseInStore(const std::string& session_id, const Caller* caller) {
  if (!IsValidSessionId(session_id)) return NotFound(session_id);
  SharedSessionStore* store = options_.shared_store;
  if (absl::Status s = CheckManagedInStore(session_id, caller); !s.ok()) return s;
  absl::Status removed = store->Remove(session_id, std::nullopt);
  if (removed.code() == absl::StatusCode::kNotFound) return NotFound(session_id);
  if (!removed.ok()) return removed;
  ForgetLocalCopy(session_id);
  return absl::OkStatus();
}

absl::StatusOr<v1::SessionSnapshot> SessionManager::ExportFromStore(const std::string& session_id,
                                                                    bool close_after,
                                                                    const Caller* caller) {
  if (!IsValidSessionId(session_id)) return NotFound(session_id);
  SharedSessionStore* store = options_.shared_store;
  if (!close_after) {
    absl::StatusOr<StoredSession> stored = store->Load(session_id);
    if (stored.status().code() == absl::StatusCode::kNotFound) return NotFound(session_id);
    if (!stored.ok()) return stored.status();
    if (caller != nullptr && !caller->CanManage(stored->owner)) return NotFound(session_id);
    return SnapshotOf(*stored);
  }
  if (absl::Status s = CheckManagedInStore(session_id, caller); !s.ok()) return s;
  // Taken over (so that whoever holds it can no longer write), then removed
  // at that epoch: no step lands between the snapshot and the close. A
  // replica that takes it over in between makes the removal fail; then try
  // again.
  for (int attempt = 0;; ++attempt) {
    absl::StatusOr<StoredSession> stored =
        store->Claim(session_id, options_.replica_id, StoreTtl(), nullptr);
    if (stored.status().code() == absl::StatusCode::kNotFound) return NotFound(session_id);
    if (!stored.ok()) return stored.status();
    absl::Status removed = store->Remove(session_id, stored->epoch);
    if (removed.code() == absl::StatusCode::kAborted && attempt < 3) continue;
    if (removed.code() == absl::StatusCode::kNotFound) return NotFound(session_id);
    if (!removed.ok()) return removed;
    ForgetLocalCopy(session_id);
    return SnapshotOf(*stored);
  }
}

void SessionManager::ReaperLoop() {
  const auto interval = absl::ToChronoNanoseconds(EffectiveReapInterval(options_));
  std::unique_lock<std::mutex> lock(reaper_mu_);
  while (!reaper_cv_.wait_for(lock, interval, [this] { return stop_reaper_; })) {
    lock.unlock();
    ReapIdle();
    lock.lock();
  }
}

void SessionManager::StopReaper() {
  {
    std::lock_guard<std::mutex> lock(reaper_mu_);
    stop_reaper_ = true;
  }
  reaper_cv_.notify_all();
  if (reaper_.joinable()) reaper_.join();
}

}  // namespace shipctl
