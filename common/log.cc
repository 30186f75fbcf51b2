#include "common/log.h"

#include <fcntl.h>
#include <unistd.h>

#include <atomic>
#include <chrono>
#include <cmath>
#include <memory>
#include <mutex>
#include <shared_mutex>
#include <utility>
#include <vector>

#include "absl/strings/ascii.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_split.h"
#include "spdlog/details/log_msg.h"
#include "spdlog/formatter.h"
#include "spdlog/logger.h"
#include "spdlog/sinks/basic_file_sink.h"
#include "spdlog/sinks/stdout_sinks.h"

namespace shipctl {
namespace {

constexpr absl::string_view kRedacted = "[redacted]";

// Whether `key` names a credential: one of its '_'-separated words is.
bool IsSecretKey(absl::string_view key) {
  for (absl::string_view word : absl::StrSplit(key, '_')) {
    const std::string lower = absl::AsciiStrToLower(word);
    if (lower == "token" || lower == "authorization" || lower == "password" ||
        lower == "secret" || lower == "apikey" || lower == "bearer") {
      return true;
    }
  }
  return false;
}

void AppendJsonString(absl::string_view s, std::string* out) {
  out->push_back('"');
  for (const char c : s) {
    const auto u = static_cast<unsigned char>(c);
    switch (c) {
      case '"': out->append("\\\""); break;
      case '\\': out->append("\\\\"); break;
      case '\n': out->append("\\n"); break;
      case '\r': out->append("\\r"); break;
      case '\t': out->append("\\t"); break;
      default:
        if (u < 0x20 || u == 0x7f) {
          static constexpr char kHex[] = "0123456789abcdef";
          out->append("\\u00");
          out->push_back(kHex[u >> 4]);
          out->push_back(kHex[u & 0xf]);
        } else {
          out->push_back(c);  // UTF-8 passes through
        }
    }
  }
  out->push_back('"');
}

// A text value is quoted when it would not read back as one token.
void AppendTextValue(absl::string_view s, std::string* out) {
  bool plain = !s.empty();
  for (const char c : s) {
    const auto u = static_cast<unsigned char>(c);
    if (u <= 0x20 || u == 0x7f || c == '"' || c == '=' || c == '\\') {
      plain = false;
      break;
    }
  }
  if (plain) {
    out->append(s.data(), s.size());
  } else {
    AppendJsonString(s, out);  // the same escapes: one line, quotes balanced
  }
}

std::string NumberText(double v) {
  if (std::isnan(v)) return "nan";
  if (std::isinf(v)) return v > 0 ? "inf" : "-inf";
  return absl::StrCat(v);
}

void AppendField(LogFormat format, const LogField& field, std::string* out) {
  const bool json = format != LogFormat::kText;
  if (json) {
    out->push_back(',');
    AppendJsonString(field.key(), out);
    out->push_back(':');
  } else {
    out->push_back(' ');
    out->append(field.key().data(), field.key().size());
    out->push_back('=');
  }
  if (IsSecretKey(field.key())) {
    if (json) {
      AppendJsonString(kRedacted, out);
    } else {
      AppendTextValue(kRedacted, out);
    }
    return;
  }
  const LogField::Value& v = field.value();
  if (const auto* s = std::get_if<absl::string_view>(&v)) {
    if (json) {
      AppendJsonString(*s, out);
    } else {
      AppendTextValue(*s, out);
    }
  } else if (const auto* b = std::get_if<bool>(&v)) {
    out->append(*b ? "true" : "false");
  } else if (const auto* i = std::get_if<int64_t>(&v)) {
    absl::StrAppend(out, *i);
  } else if (const auto* u = std::get_if<uint64_t>(&v)) {
    absl::StrAppend(out, *u);
  } else {
    const double d = std::get<double>(v);
    if (std::isfinite(d)) {
      absl::StrAppend(out, d);
    } else {
      if (json) {
        AppendJsonString(NumberText(d), out);
      } else {
        out->append(NumberText(d));
      }
    }
  }
}

// The message and the fields: what a record carries besides its time, level
// and logger, rendered once by the caller's thread.
std::string Payload(LogFormat format, absl::string_view message,
                    absl::Span<const LogField> fields) {
  std::string out;
  out.reserve(64 + 32 * fields.size());
  if (format != LogFormat::kText) {
    AppendJsonString("msg", &out);
    out.push_back(':');
    AppendJsonString(message, &out);
  } else {
    // The message is free text; a newline in it would split the record.
    for (const char c : message) out.push_back(c == '\n' || c == '\r' ? ' ' : c);
  }
  for (const LogField& field : fields) AppendField(format, field, &out);
  return out;
}

void AppendPrefix(LogFormat format, absl::Time time, LogLevel level, absl::string_view logger,
                  std::string* out) {
  const std::string ts = absl::FormatTime("%Y-%m-%dT%H:%M:%E6SZ", time, absl::UTCTimeZone());
  if (format != LogFormat::kText) {
    out->append("{\"ts\":\"");
    out->append(ts);
    out->append("\",\"level\":\"");
    out->append(LogLevelName(level).data(), LogLevelName(level).size());
    out->append("\",\"logger\":");
    AppendJsonString(logger, out);
    out->push_back(',');
  } else {
    out->append(ts);
    out->push_back(' ');
    std::string name = absl::AsciiStrToUpper(LogLevelName(level));
    name.resize(5, ' ');
    out->append(name);
    out->push_back(' ');
    out->append(logger.data(), logger.size());
    out->append(": ");
  }
}

spdlog::level::level_enum ToSpdlog(LogLevel level) {
  switch (level) {
    case LogLevel::kDebug: return spdlog::level::debug;
    case LogLevel::kInfo: return spdlog::level::info;
    case LogLevel::kWarning: return spdlog::level::warn;
    case LogLevel::kError: return spdlog::level::err;
  }
  return spdlog::level::info;
}

LogLevel FromSpdlog(spdlog::level::level_enum level) {
  switch (level) {
    case spdlog::level::trace:
    case spdlog::level::debug: return LogLevel::kDebug;
    case spdlog::level::info: return LogLevel::kInfo;
    case spdlog::level::warn: return LogLevel::kWarning;
    default: return LogLevel::kError;
  }
}

// Puts time, level and logger around the payload: spdlog supplies the time
// (taken when the record was made) and the level.
class RecordFormatter final : public spdlog::formatter {
 public:
  explicit RecordFormatter(LogFormat format) : format_(format) {}
  void format(const spdlog::details::log_msg& msg, spdlog::memory_buf_t& dest) override {
    std::string line;
    AppendPrefix(format_, absl::FromChrono(msg.time), FromSpdlog(msg.level),
                 absl::string_view(msg.logger_name.data(), msg.logger_name.size()), &line);
    line.append(msg.payload.data(), msg.payload.size());
    if (format_ != LogFormat::kText) line.push_back('}');
    line.push_back('\n');
    dest.append(line.data(), line.data() + line.size());
  }
  std::unique_ptr<spdlog::formatter> clone() const override {
    return std::make_unique<RecordFormatter>(format_);
  }

 private:
  const LogFormat format_;
};

struct Logs {
  LogFormat format = LogFormat::kText;
  std::shared_ptr<spdlog::logger> main;
  std::shared_ptr<spdlog::logger> access;  // null: no access log
};

std::shared_ptr<spdlog::logger> MakeLogger(const std::string& name, spdlog::sink_ptr sink,
                                           LogFormat format, LogLevel level) {
  sink->set_formatter(std::make_unique<RecordFormatter>(format));
  auto logger = std::make_shared<spdlog::logger>(name, std::move(sink));
  logger->set_level(ToSpdlog(level));
  logger->flush_on(spdlog::level::trace);  // every record reaches the file at once
  return logger;
}

// std::shared_mutex, not absl::Mutex: ThreadSanitizer intercepts the former's
// pthread calls but cannot see inside Debian's uninstrumented libabsl.
std::shared_mutex logs_mutex;
Logs* logs = nullptr;  // guarded by logs_mutex
// Whether logs->access is set: asked by every RPC (RpcScope), so it is read
// without the lock and without copying the loggers.
std::atomic<bool> access_log_on{false};

// The logs in effect, set up with the defaults on first use.
Logs Current() {
  {
    std::shared_lock lock(logs_mutex);
    if (logs != nullptr) return *logs;
  }
  std::unique_lock lock(logs_mutex);
  if (logs == nullptr) {
    logs = new Logs;  // never freed: records may be written until exit
    logs->format = LogFormat::kText;
    logs->main = MakeLogger("shipctl", std::make_shared<spdlog::sinks::stderr_sink_mt>(),
                            logs->format, LogLevel::kInfo);
  }
  return *logs;
}

}  // namespace

absl::StatusOr<LogLevel> ParseLogLevel(absl::string_view name) {
  const std::string lower = absl::AsciiStrToLower(name);
  if (lower == "debug") return LogLevel::kDebug;
  if (lower == "info") return LogLevel::kInfo;
  if (lower == "warn" || lower == "warning") return LogLevel::kWarning;
  if (lower == "error") return LogLevel::kError;
  return absl::InvalidArgumentError(
      absl::StrCat("unknown log level '", name, "' (debug, info, warn, error)"));
}

absl::StatusOr<LogFormat> ParseLogFormat(absl::string_view name) {
  const std::string lower = absl::AsciiStrToLower(name);
  if (lower == "auto") return LogFormat::kAuto;
  if (lower == "json") return LogFormat::kJson;
  if (lower == "text") return LogFormat::kText;
  return absl::InvalidArgumentError(
      absl::StrCat("unknown log format '", name, "' (auto, json, text)"));
}

absl::string_view LogLevelName(LogLevel level) {
  switch (level) {
    case LogLevel::kDebug: return "debug";
    case LogLevel::kInfo: return "info";
    case LogLevel::kWarning: return "warn";
    case LogLevel::kError: return "error";
  }
  return "info";
}

absl::Status InitLogging(const LogOptions& options) {
  const LogFormat format = options.format != LogFormat::kAuto ? options.format
                           : isatty(STDERR_FILENO) == 1       ? LogFormat::kText
                                                              : LogFormat::kJson;
  Logs next;
  next.format = format;
  try {
    next.main = MakeLogger(options.name, std::make_shared<spdlog::sinks::stderr_sink_mt>(),
                           format, options.level);
    if (options.access_log == "-") {
      next.access = MakeLogger(options.name, std::make_shared<spdlog::sinks::stderr_sink_mt>(),
                               format, LogLevel::kInfo);
    } else if (!options.access_log.empty()) {
      // Created here with the mode we want; spdlog then appends to it.
      const int fd = open(options.access_log.c_str(), O_WRONLY | O_CREAT | O_APPEND | O_CLOEXEC,
                          0640);
      if (fd < 0) {
        return absl::UnavailableError(
            absl::StrCat("cannot open access log '", options.access_log, "'"));
      }
      close(fd);
      next.access = MakeLogger(
          options.name,
          std::make_shared<spdlog::sinks::basic_file_sink_mt>(options.access_log, false), format,
          LogLevel::kInfo);
    }
  } catch (const spdlog::spdlog_ex& e) {
    return absl::UnavailableError(absl::StrCat("cannot set up the logs: ", e.what()));
  }
  std::unique_lock lock(logs_mutex);
  if (logs == nullptr) logs = new Logs;
  *logs = std::move(next);
  access_log_on.store(logs->access != nullptr, std::memory_order_release);
  return absl::OkStatus();
}

LogFormat CurrentLogFormat() { return Current().format; }

bool LogEnabled(LogLevel level) { return Current().main->should_log(ToSpdlog(level)); }

void Log(LogLevel level, absl::string_view message, std::initializer_list<LogField> fields) {
  const Logs current = Current();
  if (!current.main->should_log(ToSpdlog(level))) return;
  const std::string payload =
      Payload(current.format, message, absl::MakeConstSpan(fields.begin(), fields.size()));
  current.main->log(ToSpdlog(level), spdlog::string_view_t(payload.data(), payload.size()));
}

bool AccessLogEnabled() { return access_log_on.load(std::memory_order_acquire); }

void LogAccess(std::initializer_list<LogField> fields) {
  const Logs current = Current();
  if (current.access == nullptr) return;
  const std::string payload =
      Payload(current.format, "rpc", absl::MakeConstSpan(fields.begin(), fields.size()));
  current.access->log(spdlog::level::info, spdlog::string_view_t(payload.data(), payload.size()));
}

void FlushLogs() {
  const Logs current = Current();
  current.main->flush();
  if (current.access != nullptr) current.access->flush();
}

std::string FormatLogRecord(LogFormat format, absl::Time time, LogLevel level,
                            absl::string_view logger, absl::string_view message,
                            absl::Span<const LogField> fields) {
  std::string line;
  AppendPrefix(format, time, level, logger, &line);
  line += Payload(format, message, fields);
  if (format != LogFormat::kText) line.push_back('}');
  return line;
}

}  // namespace shipctl
