// SharedSessionStore on Redis (>= 6; Debian 12 ships 7.0), through hiredis.
//
// Layout, under a key prefix (default "shipctl:"):
//   <prefix>s:<id>   a hash: epoch, owner, created, member, holder, create,
//                    state, info; expires (PEXPIRE) after the idle timeout,
//                    renewed by every write
//   <prefix>index    a sorted set of "<created ns, 20 digits>:<id>", all at
//                    score 0, so ZRANGEBYLEX pages through sessions in
//                    creation order; entries whose hash has expired are
//                    dropped when a listing meets them
// Every operation that reads and writes is one Lua script (atomic in Redis),
// loaded once per connection and run with EVALSHA: a step's write is one
// round trip, and the epoch check and the write cannot be separated.
//
// Durability is Redis's: run it with appendonly yes and appendfsync always
// for "an acknowledged step is never lost" across a Redis crash (everysec
// loses up to a second of steps on a crash, nothing on a clean restart).
//
// Connections: a pool, one connection per concurrent caller, opened on
// demand with the connect timeout and dropped on any error (the next call
// opens a fresh one), so a Redis restart costs the calls in flight and
// nothing else.
#ifndef SHIPCTL_SERVER_SERVICE_REDIS_SESSION_STORE_H_
#define SHIPCTL_SERVER_SERVICE_REDIS_SESSION_STORE_H_

#include <atomic>
#include <functional>
#include <memory>
#include <mutex>
#include <string>
#include <vector>

#include "absl/base/thread_annotations.h"
#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/strings/string_view.h"
#include "absl/time/time.h"

#include "server/service/shared_session_store.h"

struct redisContext;

namespace shipctl {

// Where the store is, from --session_store.
struct RedisAddress {
  std::string host;  // TCP; empty for a unix socket
  int port = 6379;
  std::string unix_path;  // unix socket; empty for TCP
  int db = 0;
};

// Parses "redis://HOST[:PORT][/DB]" (HOST may be "[v6]") or
// "unix:///path/to/redis.sock[?db=N]". InvalidArgument, saying what is
// wrong, otherwise; also for a URL with a password in it: that would show
// in `ps` (use SHIPCTL_SESSION_STORE_PASSWORD).
absl::StatusOr<RedisAddress> ParseRedisUrl(absl::string_view url);

struct RedisStoreOptions {
  RedisAddress address;
  // AUTH with this password when not empty (from the environment, never a flag).
  std::string password;
  std::string key_prefix = "shipctl:";
  // Connecting, and each command's reply: beyond it the call is
  // Unavailable and the connection dropped.
  absl::Duration timeout = absl::Milliseconds(250);
  // Idle connections kept for reuse (more are opened when more callers
  // wait; the surplus is closed when returned).
  int max_idle_connections = 16;
  // Every store round trip: its name ("claim", "save", ...), its outcome and
  // how long it took. Called on the caller's thread; keep it cheap.
  std::function<void(absl::string_view op, const absl::Status& status, absl::Duration latency)>
      on_op;
};

class RedisSessionStore final : public SharedSessionStore {
 public:
  // Validates the options; connects lazily (a server may start before its
  // Redis). Call Ping() to find out whether Redis answers.
  static absl::StatusOr<std::unique_ptr<RedisSessionStore>> Create(RedisStoreOptions options);
  ~RedisSessionStore() override;

  absl::Status Insert(const StoredSession& session, absl::Duration ttl) override;
  absl::StatusOr<StoredSession> Claim(const std::string& id, const std::string& holder,
                                      absl::Duration ttl,
                                      const std::string* required_owner) override;
  absl::Status Save(const std::string& id, uint64_t epoch, const StoredUpdate& update,
                    absl::Duration ttl) override;
  absl::StatusOr<StoredSession> Load(const std::string& id) override;
  absl::StatusOr<uint64_t> Epoch(const std::string& id) override;
  absl::StatusOr<StoredSummary> Summary(const std::string& id) override;
  absl::Status Remove(const std::string& id, std::optional<uint64_t> epoch) override;
  absl::StatusOr<std::vector<StoredSummary>> List(int64_t after_created_unix_ns,
                                                  const std::string& after_id, int limit) override;
  absl::Status Ping() override;

  // "redis://host:port/db" or "unix:///path?db=N", for logs.
  std::string Describe() const;

 private:
  struct Connection;
  struct Reply;
  explicit RedisSessionStore(RedisStoreOptions options);

  // A pooled connection, or a new one (with AUTH, SELECT and the scripts
  // loaded). Unavailable when Redis cannot be reached.
  absl::StatusOr<std::unique_ptr<Connection>> Acquire();
  void Release(std::unique_ptr<Connection> connection);
  // Runs one command on a pooled connection; `script` >= 0 runs that Lua
  // script (EVALSHA, falling back to EVAL when Redis lost its script cache).
  absl::StatusOr<Reply> Run(absl::string_view op, int script, const std::vector<std::string>& args);

  std::string SessionKey(absl::string_view id) const;
  std::string IndexKey() const;

  const RedisStoreOptions options_;
  std::mutex pool_mu_;
  std::vector<std::unique_ptr<Connection>> idle_ ABSL_GUARDED_BY(pool_mu_);
};

}  // namespace shipctl

#endif  // SHIPCTL_SERVER_SERVICE_REDIS_SESSION_STORE_H_
