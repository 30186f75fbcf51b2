#include "server/service/redis_session_store.h"

#include <hiredis/hiredis.h>
#include <sys/socket.h>
#include <sys/time.h>

#include <array>
#include <cerrno>
#include <chrono>
#include <cstdlib>
#include <utility>

#include "absl/strings/match.h"
#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "absl/strings/strip.h"

namespace shipctl {
namespace {

// Lua scripts, one per operation that must be atomic. Indexes into
// kScripts; each returns plain values so the C++ side needs no Lua tables
// with holes (a nil inside a Lua table truncates the reply).
enum Script { kInsert = 0, kClaim, kSave, kRemove, kList, kScriptCount };

// KEYS: session, index. ARGV: ttl ms (0: none), index member, field/value pairs.
constexpr char kInsertLua[] = R"lua(
if redis.call('EXISTS', KEYS[1]) == 1 then return 0 end
redis.call('HSET', KEYS[1], unpack(ARGV, 3))
if tonumber(ARGV[1]) > 0 then redis.call('PEXPIRE', KEYS[1], ARGV[1]) end
redis.call('ZADD', KEYS[2], 0, ARGV[2])
return 1
)lua";

// KEYS: session. ARGV: ttl ms, holder, "1" to require the owner, owner.
// Returns {epoch, owner, created, create, state, info, progress}, or 0 when
// there is no such session (or it has another owner).
constexpr char kClaimLua[] = R"lua(
if redis.call('EXISTS', KEYS[1]) == 0 then return 0 end
if ARGV[3] == '1' and redis.call('HGET', KEYS[1], 'owner') ~= ARGV[4] then return 0 end
local e = redis.call('HINCRBY', KEYS[1], 'epoch', 1)
redis.call('HSET', KEYS[1], 'holder', ARGV[2])
if tonumber(ARGV[1]) > 0 then redis.call('PEXPIRE', KEYS[1], ARGV[1]) end
local v = redis.call('HMGET', KEYS[1], 'owner', 'created', 'create', 'state', 'info', 'progress')
for i = 1, 6 do if not v[i] then v[i] = '' end end
return {e, v[1], v[2], v[3], v[4], v[5], v[6]}
)lua";

// KEYS: session. ARGV: epoch, ttl ms, field/value pairs. Returns 0 when
// written, -1 when the session is gone, else the epoch that fenced it.
constexpr char kSaveLua[] = R"lua(
local e = redis.call('HGET', KEYS[1], 'epoch')
if not e then return -1 end
if e ~= ARGV[1] then return tonumber(e) end
redis.call('HSET', KEYS[1], unpack(ARGV, 3))
if tonumber(ARGV[2]) > 0 then redis.call('PEXPIRE', KEYS[1], ARGV[2]) else redis.call('PERSIST', KEYS[1]) end
return 0
)lua";

// KEYS: session, index. ARGV: the epoch required, or ''. Returns 1 when
// removed, 0 when there was none, -1 when its epoch is another.
constexpr char kRemoveLua[] = R"lua(
local v = redis.call('HMGET', KEYS[1], 'member', 'epoch')
local m = v[1]
if not m then return 0 end
if ARGV[1] ~= '' and v[2] ~= ARGV[1] then return -1 end
redis.call('DEL', KEYS[1])
redis.call('ZREM', KEYS[2], m)
return 1
)lua";

// KEYS: index. ARGV: min (ZRANGEBYLEX syntax), limit, session key prefix.
// Returns flat quadruples {member, owner, info, progress}; drops the index
// entries of
// sessions that have expired. Scans at most 4x `limit` entries so that a
// page never costs more than a bounded amount of Redis time; the caller
// asks again from the last member it saw.
constexpr char kListLua[] = R"lua(
local limit = tonumber(ARGV[2])
local members = redis.call('ZRANGEBYLEX', KEYS[1], ARGV[1], '+', 'LIMIT', 0, limit * 4)
local out = {}
local found = 0
for _, m in ipairs(members) do
  if found >= limit then break end
  local colon = string.find(m, ':', 1, true)
  local v = redis.call('HMGET', ARGV[3] .. string.sub(m, colon + 1), 'owner', 'info', 'progress')
  if v[1] then
    out[#out + 1] = m
    out[#out + 1] = v[1]
    out[#out + 1] = v[2] or ''
    out[#out + 1] = v[3] or ''
    found = found + 1
  else
    redis.call('ZREM', KEYS[1], m)
    out[#out + 1] = m
    out[#out + 1] = ''
    out[#out + 1] = false
    out[#out + 1] = ''
  end
end
return out
)lua";

constexpr std::array<const char*, kScriptCount> kScripts = {kInsertLua, kClaimLua, kSaveLua,
                                                            kRemoveLua, kListLua};

timeval TimevalOf(absl::Duration d) {
  const int64_t us = std::max<int64_t>(absl::ToInt64Microseconds(d), 1000);
  timeval tv;
  tv.tv_sec = us / 1000000;
  tv.tv_usec = us % 1000000;
  return tv;
}

// Whether a socket with nothing to read is still connected: recv() peeks
// without blocking; 0 is the peer's close, EAGAIN an open, idle socket.
bool IsOpen(int fd) {
  char byte;
  const ssize_t n = recv(fd, &byte, 1, MSG_PEEK | MSG_DONTWAIT);
  return n < 0 && (errno == EAGAIN || errno == EWOULDBLOCK);
}

std::string TtlMillis(absl::Duration ttl) {
  if (ttl == absl::InfiniteDuration() || ttl <= absl::ZeroDuration()) return "0";
  return absl::StrCat(std::max<int64_t>(absl::ToInt64Milliseconds(ttl), 1));
}

// "<created ns, 20 digits>:<id>": lexicographic order = creation order.
std::string IndexMember(int64_t created_unix_ns, absl::string_view id) {
  return absl::StrFormat("%020d:%s", std::max<int64_t>(created_unix_ns, 0), id);
}

bool ParseMember(absl::string_view member, int64_t* created, std::string* id) {
  const size_t colon = member.find(':');
  if (colon == absl::string_view::npos) return false;
  if (!absl::SimpleAtoi(member.substr(0, colon), created)) return false;
  *id = std::string(member.substr(colon + 1));
  return true;
}

}  // namespace

absl::StatusOr<RedisAddress> ParseRedisUrl(absl::string_view url) {
  RedisAddress address;
  absl::string_view rest = url;
  const auto bad = [&](absl::string_view why) {
    return absl::InvalidArgumentError(
        absl::StrCat("--session_store \"", url, "\": ", why,
                     " (expected redis://HOST[:PORT][/DB] or unix:///path/to/redis.sock[?db=N])"));
  };
  const auto parse_db = [&](absl::string_view text) -> absl::Status {
    if (!absl::SimpleAtoi(text, &address.db) || address.db < 0 || address.db > 65535) {
      return bad(absl::StrCat("database \"", text, "\" is not a number in [0, 65535]"));
    }
    return absl::OkStatus();
  };
  if (absl::ConsumePrefix(&rest, "unix://")) {
    absl::string_view path = rest;
    if (const size_t q = rest.find('?'); q != absl::string_view::npos) {
      path = rest.substr(0, q);
      absl::string_view query = rest.substr(q + 1);
      if (!absl::ConsumePrefix(&query, "db=")) return bad("the only query parameter is db=N");
      if (absl::Status s = parse_db(query); !s.ok()) return s;
    }
    if (!absl::StartsWith(path, "/")) return bad("the socket path must be absolute");
    address.unix_path = std::string(path);
    return address;
  }
  if (!absl::ConsumePrefix(&rest, "redis://")) return bad("unknown scheme");
  if (rest.find('@') != absl::string_view::npos) {
    return bad(
        "a password in the URL would show in the process list; set "
        "SHIPCTL_SESSION_STORE_PASSWORD instead");
  }
  absl::string_view hostport = rest;
  if (const size_t slash = rest.find('/'); slash != absl::string_view::npos) {
    hostport = rest.substr(0, slash);
    absl::string_view db = rest.substr(slash + 1);
    if (!db.empty()) {
      if (absl::Status s = parse_db(db); !s.ok()) return s;
    }
  }
  absl::string_view host = hostport;
  absl::string_view port;
  const bool bracketed = absl::ConsumePrefix(&host, "[");
  if (bracketed) {
    const size_t close = host.find(']');
    if (close == absl::string_view::npos) return bad("unclosed [ in the host");
    absl::string_view after = host.substr(close + 1);
    host = host.substr(0, close);
    if (!after.empty()) {
      if (!absl::ConsumePrefix(&after, ":")) return bad("junk after ]");
      port = after;
    }
  } else if (const size_t colon = host.rfind(':'); colon != absl::string_view::npos) {
    port = host.substr(colon + 1);
    host = host.substr(0, colon);
  }
  if (host.empty()) return bad("no host");
  if (!bracketed && host.find(':') != absl::string_view::npos) {
    return bad("more than one ':' (an IPv6 host goes in [brackets])");
  }
  if (!port.empty() &&
      (!absl::SimpleAtoi(port, &address.port) || address.port <= 0 || address.port > 65535)) {
    return bad(absl::StrCat("port \"", port, "\" is not in [1, 65535]"));
  }
  address.host = std::string(host);
  return address;
}

// ---------------------------------------------------------------------------

struct RedisSessionStore::Connection {
  redisContext* context = nullptr;
  std::array<std::string, kScriptCount> sha;
  ~Connection() {
    if (context != nullptr) redisFree(context);
  }
};

struct RedisSessionStore::Reply {
  struct Free {
    void operator()(redisReply* r) const { freeReplyObject(r); }
  };
  std::unique_ptr<redisReply, Free> reply;
  const redisReply& operator*() const { return *reply; }
  const redisReply* operator->() const { return reply.get(); }
};

namespace {

absl::string_view Str(const redisReply& r) {
  if (r.type != REDIS_REPLY_STRING && r.type != REDIS_REPLY_STATUS) return {};
  return absl::string_view(r.str, r.len);
}

// One command, with binary-safe arguments. Null on a connection error.
redisReply* Command(redisContext* c, const std::vector<std::string>& args) {
  std::vector<const char*> argv;
  std::vector<size_t> argvlen;
  argv.reserve(args.size());
  argvlen.reserve(args.size());
  for (const std::string& a : args) {
    argv.push_back(a.data());
    argvlen.push_back(a.size());
  }
  return static_cast<redisReply*>(
      redisCommandArgv(c, static_cast<int>(args.size()), argv.data(), argvlen.data()));
}

}  // namespace

absl::StatusOr<std::unique_ptr<RedisSessionStore>> RedisSessionStore::Create(
    RedisStoreOptions options) {
  const RedisAddress& a = options.address;
  if (a.host.empty() == a.unix_path.empty()) {
    return absl::InvalidArgumentError("session store: exactly one of host and unix_path");
  }
  if (options.timeout <= absl::ZeroDuration()) {
    return absl::InvalidArgumentError("session store timeout must be > 0");
  }
  if (options.key_prefix.empty()) {
    return absl::InvalidArgumentError("session store key prefix must not be empty");
  }
  return std::unique_ptr<RedisSessionStore>(new RedisSessionStore(std::move(options)));
}

RedisSessionStore::RedisSessionStore(RedisStoreOptions options) : options_(std::move(options)) {}

RedisSessionStore::~RedisSessionStore() = default;

std::string RedisSessionStore::Describe() const {
  const RedisAddress& a = options_.address;
  if (!a.unix_path.empty()) return absl::StrCat("unix://", a.unix_path, "?db=", a.db);
  const bool v6 = a.host.find(':') != std::string::npos;
  return absl::StrCat("redis://", v6 ? "[" : "", a.host, v6 ? "]" : "", ":", a.port, "/", a.db);
}

std::string RedisSessionStore::SessionKey(absl::string_view id) const {
  return absl::StrCat(options_.key_prefix, "s:", id);
}
std::string RedisSessionStore::IndexKey() const {
  return absl::StrCat(options_.key_prefix, "index");
}

absl::StatusOr<std::unique_ptr<RedisSessionStore::Connection>> RedisSessionStore::Acquire() {
  for (;;) {
    std::unique_ptr<Connection> c;
    {
      std::lock_guard<std::mutex> lock(pool_mu_);
      if (idle_.empty()) break;
      c = std::move(idle_.back());
      idle_.pop_back();
    }
    // A pooled connection whose Redis went away (a restart, a crash: the
    // kernel closed the socket) reads as end of file: drop it here rather
    // than fail the call that would have used it.
    if (IsOpen(c->context->fd)) return c;
  }
  const RedisAddress& a = options_.address;
  const timeval tv = TimevalOf(options_.timeout);
  auto c = std::make_unique<Connection>();
  c->context = a.unix_path.empty() ? redisConnectWithTimeout(a.host.c_str(), a.port, tv)
                                   : redisConnectUnixWithTimeout(a.unix_path.c_str(), tv);
  const auto failed = [&](absl::string_view what) {
    return absl::UnavailableError(absl::StrCat("session store ", Describe(), ": ", what));
  };
  if (c->context == nullptr) return failed("out of memory");
  if (c->context->err != 0) return failed(c->context->errstr);
  if (redisSetTimeout(c->context, tv) != REDIS_OK) return failed("cannot set the timeout");
  // TCP keepalive notices a peer that vanished without closing; on a unix
  // socket it fails (and would leave the context in error for every call).
  if (a.unix_path.empty() && redisEnableKeepAlive(c->context) != REDIS_OK) {
    return failed(c->context->errstr);
  }
  const auto setup = [&](const std::vector<std::string>& args) -> absl::StatusOr<Reply> {
    Reply r{std::unique_ptr<redisReply, Reply::Free>(Command(c->context, args))};
    if (r.reply == nullptr) return failed(c->context->errstr);
    if (r->type == REDIS_REPLY_ERROR) {
      return failed(absl::StrCat(args.front(), ": ", absl::string_view(r->str, r->len)));
    }
    return r;
  };
  if (!options_.password.empty()) {
    if (absl::StatusOr<Reply> r = setup({"AUTH", options_.password}); !r.ok()) return r.status();
  }
  if (a.db != 0) {
    if (absl::StatusOr<Reply> r = setup({"SELECT", absl::StrCat(a.db)}); !r.ok()) return r.status();
  }
  for (int i = 0; i < kScriptCount; ++i) {
    absl::StatusOr<Reply> r = setup({"SCRIPT", "LOAD", kScripts[i]});
    if (!r.ok()) return r.status();
    c->sha[i] = std::string(Str(**r));
  }
  return c;
}

void RedisSessionStore::Release(std::unique_ptr<Connection> connection) {
  std::lock_guard<std::mutex> lock(pool_mu_);
  if (static_cast<int>(idle_.size()) < options_.max_idle_connections) {
    idle_.push_back(std::move(connection));
  }
}

absl::StatusOr<RedisSessionStore::Reply> RedisSessionStore::Run(
    absl::string_view op, int script, const std::vector<std::string>& args) {
  const auto start = std::chrono::steady_clock::now();
  const auto report = [&](const absl::Status& status) {
    if (options_.on_op) {
      options_.on_op(op, status, absl::FromChrono(std::chrono::steady_clock::now() - start));
    }
  };
  absl::StatusOr<std::unique_ptr<Connection>> c = Acquire();
  if (!c.ok()) {
    report(c.status());
    return c.status();
  }
  std::vector<std::string> command;
  if (script >= 0) {
    command.reserve(args.size() + 2);
    command.push_back("EVALSHA");
    command.push_back((*c)->sha[script]);
  }
  command.insert(command.end(), args.begin(), args.end());
  Reply r{std::unique_ptr<redisReply, Reply::Free>(Command((*c)->context, command))};
  if (r.reply != nullptr && r->type == REDIS_REPLY_ERROR && script >= 0 &&
      absl::StartsWith(absl::string_view(r->str, r->len), "NOSCRIPT")) {
    // Redis lost its script cache (SCRIPT FLUSH, a failover): run the
    // source, which also caches it again.
    command[0] = "EVAL";
    command[1] = kScripts[script];
    r.reply.reset(Command((*c)->context, command));
  }
  if (r.reply == nullptr) {
    // The connection is unusable (reset, timeout): drop it.
    absl::Status s = absl::UnavailableError(
        absl::StrCat("session store ", Describe(), ": ", op, ": ", (*c)->context->errstr));
    report(s);
    return s;
  }
  if (r->type == REDIS_REPLY_ERROR) {
    // LOADING (a restarting Redis reading its AOF), MISCONF, OOM...: Redis
    // is there but cannot serve; the next call tries a fresh connection.
    absl::Status s = absl::UnavailableError(absl::StrCat("session store ", Describe(), ": ", op,
                                                         ": ", absl::string_view(r->str, r->len)));
    report(s);
    return s;
  }
  Release(*std::move(c));
  report(absl::OkStatus());
  return r;
}

namespace {

absl::Status NoSession(const std::string& id) {
  return absl::NotFoundError(absl::StrCat("session \"", id, "\" is not in the session store"));
}

absl::Status Malformed(absl::string_view op) {
  return absl::UnavailableError(absl::StrCat("session store: unexpected reply to ", op));
}

}  // namespace

absl::Status RedisSessionStore::Insert(const StoredSession& s, absl::Duration ttl) {
  std::vector<std::string> args = {
      "2",
      SessionKey(s.id),
      IndexKey(),
      TtlMillis(ttl),
      IndexMember(s.created_unix_ns, s.id),
      "epoch",
      absl::StrCat(s.epoch == 0 ? 1 : s.epoch),
      "owner",
      s.owner,
      "created",
      absl::StrCat(s.created_unix_ns),
      "member",
      IndexMember(s.created_unix_ns, s.id),
      "create",
      s.create_request,
      "state",
      s.state,
      "info",
      s.info,
      "progress",
      s.progress,
  };
  absl::StatusOr<Reply> r = Run("insert", kInsert, args);
  if (!r.ok()) return r.status();
  if ((*r)->type != REDIS_REPLY_INTEGER) return Malformed("insert");
  if ((*r)->integer == 0) {
    return absl::AlreadyExistsError(absl::StrCat("session \"", s.id, "\" already exists"));
  }
  return absl::OkStatus();
}

absl::StatusOr<StoredSession> RedisSessionStore::Claim(const std::string& id,
                                                       const std::string& holder,
                                                       absl::Duration ttl,
                                                       const std::string* required_owner) {
  absl::StatusOr<Reply> r =
      Run("claim", kClaim,
          {"1", SessionKey(id), TtlMillis(ttl), holder, required_owner != nullptr ? "1" : "0",
           required_owner != nullptr ? *required_owner : ""});
  if (!r.ok()) return r.status();
  if ((*r)->type == REDIS_REPLY_INTEGER) return NoSession(id);
  if ((*r)->type != REDIS_REPLY_ARRAY || (*r)->elements != 7 ||
      (*r)->element[0]->type != REDIS_REPLY_INTEGER) {
    return Malformed("claim");
  }
  StoredSession s;
  s.id = id;
  s.epoch = static_cast<uint64_t>((*r)->element[0]->integer);
  s.owner = std::string(Str(*(*r)->element[1]));
  if (!absl::SimpleAtoi(Str(*(*r)->element[2]), &s.created_unix_ns)) return Malformed("claim");
  s.create_request = std::string(Str(*(*r)->element[3]));
  s.state = std::string(Str(*(*r)->element[4]));
  s.info = std::string(Str(*(*r)->element[5]));
  s.progress = std::string(Str(*(*r)->element[6]));
  return s;
}

absl::Status RedisSessionStore::Save(const std::string& id, uint64_t epoch,
                                     const StoredUpdate& update, absl::Duration ttl) {
  std::vector<std::string> args = {"1",     SessionKey(id), absl::StrCat(epoch), TtlMillis(ttl),
                                   "state", update.state,   "progress",          update.progress};
  if (update.create_request.has_value()) {
    args.push_back("create");
    args.push_back(*update.create_request);
  }
  if (update.info.has_value()) {
    args.push_back("info");
    args.push_back(*update.info);
  }
  absl::StatusOr<Reply> r = Run("save", kSave, args);
  if (!r.ok()) return r.status();
  if ((*r)->type != REDIS_REPLY_INTEGER) return Malformed("save");
  if ((*r)->integer == -1) return NoSession(id);
  if ((*r)->integer != 0) {
    return absl::AbortedError(
        absl::StrCat("session \"", id, "\" was taken over by another replica ", "(its epoch is ",
                     (*r)->integer, ", this replica held ", epoch, ")"));
  }
  return absl::OkStatus();
}

absl::StatusOr<StoredSession> RedisSessionStore::Load(const std::string& id) {
  absl::StatusOr<Reply> r = Run("load", -1,
                                {"HMGET", SessionKey(id), "epoch", "owner", "created", "create",
                                 "state", "info", "progress"});
  if (!r.ok()) return r.status();
  if ((*r)->type != REDIS_REPLY_ARRAY || (*r)->elements != 7) return Malformed("load");
  if ((*r)->element[0]->type != REDIS_REPLY_STRING) return NoSession(id);
  StoredSession s;
  s.id = id;
  if (!absl::SimpleAtoi(Str(*(*r)->element[0]), &s.epoch) ||
      !absl::SimpleAtoi(Str(*(*r)->element[2]), &s.created_unix_ns)) {
    return Malformed("load");
  }
  s.owner = std::string(Str(*(*r)->element[1]));
  s.create_request = std::string(Str(*(*r)->element[3]));
  s.state = std::string(Str(*(*r)->element[4]));
  s.info = std::string(Str(*(*r)->element[5]));
  s.progress = std::string(Str(*(*r)->element[6]));
  return s;
}

absl::StatusOr<uint64_t> RedisSessionStore::Epoch(const std::string& id) {
  absl::StatusOr<Reply> r = Run("epoch", -1, {"HGET", SessionKey(id), "epoch"});
  if (!r.ok()) return r.status();
  if ((*r)->type == REDIS_REPLY_NIL) return NoSession(id);
  uint64_t epoch = 0;
  if ((*r)->type != REDIS_REPLY_STRING || !absl::SimpleAtoi(Str(**r), &epoch)) {
    return Malformed("epoch");
  }
  return epoch;
}

absl::StatusOr<StoredSummary> RedisSessionStore::Summary(const std::string& id) {
  absl::StatusOr<Reply> r =
      Run("summary", -1, {"HMGET", SessionKey(id), "owner", "created", "info", "progress"});
  if (!r.ok()) return r.status();
  if ((*r)->type != REDIS_REPLY_ARRAY || (*r)->elements != 4) return Malformed("summary");
  if ((*r)->element[0]->type != REDIS_REPLY_STRING) return NoSession(id);
  StoredSummary s;
  s.id = id;
  s.owner = std::string(Str(*(*r)->element[0]));
  if (!absl::SimpleAtoi(Str(*(*r)->element[1]), &s.created_unix_ns)) return Malformed("summary");
  s.info = std::string(Str(*(*r)->element[2]));
  s.progress = std::string(Str(*(*r)->element[3]));
  return s;
}

absl::Status RedisSessionStore::Remove(const std::string& id, std::optional<uint64_t> epoch) {
  absl::StatusOr<Reply> r =
      Run("remove", kRemove,
          {"2", SessionKey(id), IndexKey(), epoch.has_value() ? absl::StrCat(*epoch) : ""});
  if (!r.ok()) return r.status();
  if ((*r)->type != REDIS_REPLY_INTEGER) return Malformed("remove");
  if ((*r)->integer == 0) return NoSession(id);
  if ((*r)->integer == -1) {
    return absl::AbortedError(
        absl::StrCat("session \"", id, "\" was taken over while it was being removed"));
  }
  return absl::OkStatus();
}

absl::StatusOr<std::vector<StoredSummary>> RedisSessionStore::List(int64_t after_created_unix_ns,
                                                                   const std::string& after_id,
                                                                   int limit) {
  std::vector<StoredSummary> out;
  if (limit <= 0) return out;
  std::string min = after_id.empty() ? "-" : "(" + IndexMember(after_created_unix_ns, after_id);
  // A page of expired entries only (all dropped) is asked again from where
  // it ended, so a listing of many expired sessions still terminates with
  // every live one.
  while (static_cast<int>(out.size()) < limit) {
    const int want = limit - static_cast<int>(out.size());
    absl::StatusOr<Reply> r =
        Run("list", kList,
            {"1", IndexKey(), min, absl::StrCat(want), absl::StrCat(options_.key_prefix, "s:")});
    if (!r.ok()) return r.status();
    if ((*r)->type != REDIS_REPLY_ARRAY || (*r)->elements % 4 != 0) return Malformed("list");
    if ((*r)->elements == 0) break;
    for (size_t i = 0; i < (*r)->elements; i += 4) {
      const absl::string_view member = Str(*(*r)->element[i]);
      min = absl::StrCat("(", member);
      if ((*r)->element[i + 2]->type != REDIS_REPLY_STRING) continue;  // expired
      StoredSummary s;
      if (!ParseMember(member, &s.created_unix_ns, &s.id)) return Malformed("list");
      s.owner = std::string(Str(*(*r)->element[i + 1]));
      s.info = std::string(Str(*(*r)->element[i + 2]));
      s.progress = std::string(Str(*(*r)->element[i + 3]));
      out.push_back(std::move(s));
    }
  }
  return out;
}

absl::Status RedisSessionStore::Ping() {
  absl::StatusOr<Reply> r = Run("ping", -1, {"PING"});
  if (!r.ok()) return r.status();
  return absl::OkStatus();
}

}  // namespace shipctl
