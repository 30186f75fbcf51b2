#include "server/service/state_store.h"

#include <dirent.h>
#include <fcntl.h>
#include <sys/file.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <array>
#include <cerrno>
#include <cstdint>
#include <cstring>
#include <utility>

#include "absl/strings/escaping.h"
#include "absl/strings/match.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "absl/strings/strip.h"
#include "absl/time/clock.h"

namespace shipctl {
namespace {

constexpr absl::string_view kSuffix = ".snapshot";
constexpr absl::string_view kTmpSuffix = ".snapshot.tmp";
constexpr absl::string_view kCorruptSuffix = ".corrupt";
constexpr char kLockName[] = ".lock";
// A snapshot is a few KiB; anything far larger is not one of ours.
constexpr off_t kMaxFileBytes = 64 << 20;

absl::Status Errno(absl::string_view what, const std::string& path) {
  return absl::UnavailableError(absl::StrCat(what, " ", path, ": ", std::strerror(errno)));
}

// Writes all of `data` to `fd`, retrying short writes and EINTR.
bool WriteAll(int fd, const std::string& data) {
  size_t done = 0;
  while (done < data.size()) {
    const ssize_t n = ::write(fd, data.data() + done, data.size() - done);
    if (n < 0 && errno == EINTR) continue;
    if (n <= 0) return false;
    done += static_cast<size_t>(n);
  }
  return true;
}

// CRC-32C (Castagnoli), reflected, as in iSCSI/ext4: detects every burst
// error of up to 32 bits, so any flipped bit.
constexpr std::array<uint32_t, 256> MakeCrc32cTable() {
  std::array<uint32_t, 256> table{};
  for (uint32_t i = 0; i < 256; ++i) {
    uint32_t c = i;
    for (int k = 0; k < 8; ++k) c = (c & 1) ? (c >> 1) ^ 0x82F63B78u : c >> 1;
    table[i] = c;
  }
  return table;
}
constexpr std::array<uint32_t, 256> kCrc32cTable = MakeCrc32cTable();

// The integrity trailer appended to the serialised snapshot: field
// kChecksumField of wire type fixed32 (a 5-byte tag, then the CRC-32C of
// every byte before the tag, little-endian). To a protobuf parser it is an
// unknown field, so the file stays a valid SessionSnapshot for any reader
// (an older server loads it; the CRC is simply not checked there).
constexpr uint32_t kChecksumField = (1u << 29) - 1;  // the largest field number
constexpr char kChecksumTag[] = {'\xfd', '\xff', '\xff', '\xff', '\x0f'};  // (field << 3) | 5
constexpr size_t kTrailerBytes = sizeof(kChecksumTag) + 4;
static_assert(((uint64_t{kChecksumField} << 3) | 5) == 0xFFFFFFFDu);

void AppendChecksumTrailer(std::string* bytes) {
  const uint32_t crc = Crc32c(*bytes);
  bytes->append(kChecksumTag, sizeof(kChecksumTag));
  for (int i = 0; i < 4; ++i) bytes->push_back(static_cast<char>((crc >> (8 * i)) & 0xff));
}

int FsyncRetry(int fd) {
  int rc;
  do {
    rc = ::fsync(fd);
  } while (rc != 0 && errno == EINTR);
  return rc;
}

}  // namespace

uint32_t Crc32c(absl::string_view data) {
  uint32_t c = 0xFFFFFFFFu;
  for (const char ch : data) c = kCrc32cTable[(c ^ static_cast<uint8_t>(ch)) & 0xff] ^ (c >> 8);
  return c ^ 0xFFFFFFFFu;
}

absl::StatusOr<absl::string_view> SnapshotPayload(absl::string_view file, bool* checksummed) {
  *checksummed = false;
  if (file.size() < kTrailerBytes ||
      file.substr(file.size() - kTrailerBytes, sizeof(kChecksumTag)) !=
          absl::string_view(kChecksumTag, sizeof(kChecksumTag))) {
    return file;  // written before snapshots had a checksum
  }
  const absl::string_view payload = file.substr(0, file.size() - kTrailerBytes);
  uint32_t stored = 0;
  for (int i = 0; i < 4; ++i) {
    stored |= uint32_t{static_cast<uint8_t>(file[file.size() - 4 + i])} << (8 * i);
  }
  if (const uint32_t computed = Crc32c(payload); computed != stored) {
    return absl::DataLossError(absl::StrFormat(
        "checksum mismatch (stored CRC-32C %08x, computed %08x): the file is damaged", stored,
        computed));
  }
  *checksummed = true;
  return payload;
}

bool IsValidSessionId(absl::string_view id) {
  if (id.size() != 32) return false;
  return std::all_of(id.begin(), id.end(),
                     [](char c) { return (c >= '0' && c <= '9') || (c >= 'a' && c <= 'f'); });
}

StateStore::StateStore(std::string dir, int dir_fd, int lock_fd)
    : dir_(std::move(dir)), dir_fd_(dir_fd), lock_fd_(lock_fd) {}

StateStore::~StateStore() {
  ::close(lock_fd_);  // releases the flock
  ::close(dir_fd_);
}

absl::StatusOr<std::unique_ptr<StateStore>> StateStore::Open(const std::string& dir_in) {
  if (dir_in.empty()) return absl::InvalidArgumentError("state_dir is empty");
  std::string dir(absl::StripSuffix(dir_in, "/"));
  if (dir.empty()) dir = "/";
  if (::mkdir(dir.c_str(), 0700) != 0 && errno != EEXIST) return Errno("cannot create", dir);
  const int dir_fd = ::open(dir.c_str(), O_RDONLY | O_DIRECTORY | O_CLOEXEC);
  if (dir_fd < 0) return Errno("cannot open directory", dir);
  const std::string lock_path = absl::StrCat(dir, "/", kLockName);
  const int lock_fd = ::open(lock_path.c_str(), O_RDWR | O_CREAT | O_CLOEXEC, 0600);
  if (lock_fd < 0) {
    absl::Status s = Errno("cannot open", lock_path);
    ::close(dir_fd);
    return s;
  }
  if (::flock(lock_fd, LOCK_EX | LOCK_NB) != 0) {
    const bool busy = errno == EWOULDBLOCK;
    absl::Status s =
        busy ? absl::FailedPreconditionError(absl::StrCat(
                   "state_dir ", dir, " is in use by another process (", lock_path, " is locked)"))
             : Errno("cannot lock", lock_path);
    ::close(lock_fd);
    ::close(dir_fd);
    return s;
  }
  std::unique_ptr<StateStore> store(new StateStore(dir, dir_fd, lock_fd));

  // Leftovers of a write interrupted by a crash: the old file (if any) is
  // still in place, so these are garbage.
  if (DIR* d = ::opendir(dir.c_str())) {
    while (const dirent* e = ::readdir(d)) {
      if (absl::EndsWith(e->d_name, kTmpSuffix)) ::unlinkat(dir_fd, e->d_name, 0);
    }
    ::closedir(d);
  }
  return store;
}

std::string StateStore::PathFor(absl::string_view session_id) const {
  return absl::StrCat(dir_, "/", session_id, kSuffix);
}

absl::Status StateStore::SyncDir() {
  if (FsyncRetry(dir_fd_) != 0) return Errno("cannot fsync", dir_);
  return absl::OkStatus();
}

absl::Status StateStore::Write(const v1::SessionSnapshot& snapshot) {
  return Write(std::vector<v1::SessionSnapshot>{snapshot});
}

absl::Status StateStore::Write(const std::vector<v1::SessionSnapshot>& snapshots,
                               std::vector<std::string>* failed, const Keep& keep) {
  std::lock_guard<std::mutex> batch(batch_mu_);
  {
    std::lock_guard<std::mutex> lock(files_mu_);
    batch_active_ = true;
    removed_during_batch_.clear();
  }
  absl::Status first = absl::OkStatus();
  const auto fail = [&](const std::string& id, absl::Status s) {
    if (first.ok()) first = std::move(s);
    if (failed != nullptr) failed->push_back(id);
  };

  // 1. Every temporary file written, still open.
  struct Pending {
    std::string id;
    std::string tmp;
    int fd;
    bool durable = false;
  };
  std::vector<Pending> pending;
  pending.reserve(snapshots.size());
  std::string bytes;
  for (const v1::SessionSnapshot& snap : snapshots) {
    const std::string& id = snap.session_id();
    if (!IsValidSessionId(id)) {
      fail(id, absl::InvalidArgumentError(absl::StrCat("snapshot has an invalid session_id \"",
                                                       absl::CHexEscape(id.substr(0, 64)), "\"")));
      continue;
    }
    bytes.clear();
    if (!snap.SerializeToString(&bytes)) {
      fail(id, absl::InternalError(absl::StrCat("cannot serialise the snapshot of ", id)));
      continue;
    }
    AppendChecksumTrailer(&bytes);
    std::string tmp = absl::StrCat(dir_, "/", id, kTmpSuffix);
    const int fd = ::open(tmp.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0600);
    if (fd < 0) {
      fail(id, Errno("cannot create", tmp));
      continue;
    }
    if (!WriteAll(fd, bytes)) {
      fail(id, Errno("cannot write", tmp));
      ::close(fd);
      ::unlink(tmp.c_str());
      continue;
    }
    pending.push_back({id, std::move(tmp), fd, false});
  }

  // 2. Their data durable before any of them replaces a file.
  const bool use_syncfs = pending.size() > kSyncfsThreshold;
  absl::Status syncfs_status = absl::OkStatus();
  if (use_syncfs && ::syncfs(pending.front().fd) != 0) {
    syncfs_status = Errno("syncfs failed on the file system of", dir_);
  }
  for (Pending& p : pending) {
    absl::Status synced = syncfs_status;
    if (!use_syncfs && FsyncRetry(p.fd) != 0) synced = Errno("cannot fsync", p.tmp);
    ::close(p.fd);
    p.durable = synced.ok();
    if (!p.durable) {
      fail(p.id, std::move(synced));
      ::unlink(p.tmp.c_str());
    }
  }

  // 3. The renames, unless the session was removed meanwhile.
  bool renamed = false;
  for (const Pending& p : pending) {
    if (!p.durable) continue;
    std::lock_guard<std::mutex> lock(files_mu_);
    if (removed_during_batch_.contains(p.id) || (keep && !keep(p.id))) {
      ::unlink(p.tmp.c_str());
      continue;
    }
    const std::string path = PathFor(p.id);
    if (::rename(p.tmp.c_str(), path.c_str()) != 0) {
      fail(p.id, Errno("cannot rename to", path));
      ::unlink(p.tmp.c_str());
      continue;
    }
    renamed = true;
  }
  {
    std::lock_guard<std::mutex> lock(files_mu_);
    batch_active_ = false;
    removed_during_batch_.clear();
  }
  // 4. The renames themselves durable.
  if (renamed) {
    if (absl::Status s = SyncDir(); !s.ok() && first.ok()) first = s;
  }
  return first;
}

absl::Status StateStore::Remove(const std::string& session_id) {
  if (!IsValidSessionId(session_id)) {
    return absl::InvalidArgumentError("cannot remove a snapshot: invalid session id");
  }
  const std::string path = PathFor(session_id);
  bool removed = false;
  {
    std::lock_guard<std::mutex> lock(files_mu_);
    if (batch_active_) removed_during_batch_.insert(session_id);
    if (::unlink(path.c_str()) == 0) {
      removed = true;
    } else if (errno != ENOENT) {
      return Errno("cannot remove", path);
    }
  }
  return removed ? SyncDir() : absl::OkStatus();
}

absl::Status StateStore::Quarantine(const std::string& session_id) {
  if (!IsValidSessionId(session_id)) {
    return absl::InvalidArgumentError("cannot quarantine a snapshot: invalid session id");
  }
  const std::string path = PathFor(session_id);
  const std::string to = absl::StrCat(path, kCorruptSuffix);
  {
    std::lock_guard<std::mutex> lock(files_mu_);
    if (::rename(path.c_str(), to.c_str()) != 0) return Errno("cannot rename", path);
  }
  return SyncDir();
}

StateStore::Loaded StateStore::Load() {
  Loaded out;
  std::vector<std::string> names;
  if (DIR* d = ::opendir(dir_.c_str())) {
    while (const dirent* e = ::readdir(d)) {
      if (absl::EndsWith(e->d_name, kSuffix)) names.emplace_back(e->d_name);
    }
    ::closedir(d);
  } else {
    out.problems.push_back(absl::StrCat("cannot list ", dir_, ": ", std::strerror(errno)));
    return out;
  }
  std::sort(names.begin(), names.end());

  bool quarantined = false;
  for (const std::string& name : names) {
    const std::string path = absl::StrCat(dir_, "/", name);
    const absl::string_view stem = absl::StripSuffix(name, kSuffix);
    std::string problem;
    v1::SessionSnapshot snap;
    if (!IsValidSessionId(stem)) {
      problem = "the name is not <session id>.snapshot";
    } else {
      const int fd = ::open(path.c_str(), O_RDONLY | O_CLOEXEC);
      struct stat st;
      if (fd < 0 || ::fstat(fd, &st) != 0) {
        problem = absl::StrCat("cannot read: ", std::strerror(errno));
      } else if (!S_ISREG(st.st_mode)) {
        problem = "not a regular file";
      } else if (st.st_size > kMaxFileBytes) {
        problem = absl::StrCat("too large (", st.st_size, " bytes)");
      } else {
        std::string bytes(static_cast<size_t>(st.st_size), '\0');
        size_t got = 0;
        while (got < bytes.size()) {
          const ssize_t n = ::read(fd, bytes.data() + got, bytes.size() - got);
          if (n < 0 && errno == EINTR) continue;
          if (n <= 0) break;
          got += static_cast<size_t>(n);
        }
        bool checksummed = false;
        absl::StatusOr<absl::string_view> payload =
            got == bytes.size() ? SnapshotPayload(bytes, &checksummed) : absl::string_view();
        if (got != bytes.size()) {
          problem = absl::StrCat("short read (", got, " of ", bytes.size(), " bytes)");
        } else if (!payload.ok()) {
          problem = std::string(payload.status().message());
        } else if (!snap.ParseFromArray(payload->data(), static_cast<int>(payload->size()))) {
          problem = "not a SessionSnapshot";
        } else {
          // Nothing of ours is unknown: what is (a checksum trailer whose tag
          // was damaged, so the file read as unchecked) must not travel on.
          snap.DiscardUnknownFields();
          if (snap.session_id() != stem) {
            problem = absl::StrCat("holds session \"", absl::CHexEscape(snap.session_id()),
                                   "\", not the one its name says");
          }
        }
      }
      if (fd >= 0) ::close(fd);
    }
    if (problem.empty()) {
      out.snapshots.push_back(std::move(snap));
      continue;
    }
    const std::string to = absl::StrCat(path, kCorruptSuffix);
    if (::rename(path.c_str(), to.c_str()) == 0) {
      quarantined = true;
      absl::StrAppend(&problem, " (quarantined as ", name, kCorruptSuffix, ")");
    } else {
      absl::StrAppend(&problem, " (and cannot be renamed: ", std::strerror(errno), ")");
    }
    out.problems.push_back(absl::StrCat(name, ": ", problem));
  }
  if (quarantined) SyncDir().IgnoreError();
  std::stable_sort(out.snapshots.begin(), out.snapshots.end(), [](const auto& a, const auto& b) {
    return a.created_unix_s() < b.created_unix_s();
  });
  return out;
}

// ---------------------------------------------------------------- SnapshotWriter

SnapshotWriter::SnapshotWriter(StateStore* store, absl::Duration interval, Collect collect,
                               StateStore::Keep keep, Log log)
    : store_(store),
      interval_(interval),
      collect_(std::move(collect)),
      keep_(std::move(keep)),
      log_(std::move(log)),
      thread_([this] { Loop(); }) {}

SnapshotWriter::~SnapshotWriter() { Stop(); }

void SnapshotWriter::Stop() {
  {
    std::lock_guard<std::mutex> lock(mu_);
    stop_ = true;
  }
  cv_.notify_all();
  if (thread_.joinable()) thread_.join();
}

int SnapshotWriter::rounds() const {
  std::lock_guard<std::mutex> lock(mu_);
  return rounds_;
}

absl::Status SnapshotWriter::RunRound() {
  bool all;
  {
    std::lock_guard<std::mutex> lock(mu_);
    all = last_failed_;
  }
  const absl::Time start = absl::Now();
  const std::vector<v1::SessionSnapshot> snapshots = collect_(all);
  const absl::Time collected = absl::Now();
  absl::Status s = absl::OkStatus();
  if (!snapshots.empty()) s = store_->Write(snapshots, nullptr, keep_);
  const absl::Time written = absl::Now();
  if (!s.ok() && log_) {
    log_(absl::StrCat("cannot write session snapshots to ", store_->dir(), ": ", s.message()));
  }
  // A round longer than the interval means snapshots lag behind it (a slow
  // disk, or very many sessions): worth knowing about kill -9.
  if (written - start > interval_ && log_) {
    log_(absl::StrCat("snapshot round of ", snapshots.size(), " sessions took ",
                      absl::FormatDuration(written - start), " (collect ",
                      absl::FormatDuration(collected - start), "), more than the interval ",
                      absl::FormatDuration(interval_)));
  }
  std::lock_guard<std::mutex> lock(mu_);
  // After a failure, rewrite everything next round: the failed sessions
  // were already counted as saved by collect.
  last_failed_ = !s.ok();
  ++rounds_;
  return s;
}

absl::Status SnapshotWriter::Flush() { return RunRound(); }

void SnapshotWriter::Loop() {
  const auto interval = absl::ToChronoNanoseconds(interval_);
  std::unique_lock<std::mutex> lock(mu_);
  while (!cv_.wait_for(lock, interval, [this] { return stop_; })) {
    lock.unlock();
    RunRound().IgnoreError();  // logged
    lock.lock();
  }
}

}  // namespace shipctl
