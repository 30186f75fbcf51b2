// The process's logs: one record a line, with a UTC timestamp, a level, the
// program's name, a message and typed fields (session, method, code,
// latency_ms, ...). Two formats: JSON lines for log collectors (journald,
// Docker, Kubernetes, Loki) and a text form for people at a terminal; the
// default picks JSON unless stderr is a terminal. An optional access log
// gets one record per RPC.
//
// Built on spdlog (Debian's libspdlog 1.10): its sinks are thread-safe, write
// whole lines and flush each one, so records of concurrent threads never
// interleave; the formatting of a record is ours (formatter below), so that
// every JSON line is valid JSON whatever a message contains.
//
// Secrets: a field whose key names a credential ("token", "authorization",
// "password", "secret", in any case, as the key or a part of it) is written
// as "[redacted]", whatever the caller passes; nothing here reads call
// metadata.
#ifndef SHIPCTL_COMMON_LOG_H_
#define SHIPCTL_COMMON_LOG_H_

#include <cstdint>
#include <initializer_list>
#include <string>
#include <variant>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/strings/string_view.h"
#include "absl/time/time.h"
#include "absl/types/span.h"

namespace shipctl {

enum class LogLevel { kDebug = 0, kInfo = 1, kWarning = 2, kError = 3 };
enum class LogFormat { kAuto, kJson, kText };

// "debug", "info", "warn" (or "warning"), "error"; INVALID_ARGUMENT otherwise.
absl::StatusOr<LogLevel> ParseLogLevel(absl::string_view name);
// "auto", "json", "text"; INVALID_ARGUMENT otherwise.
absl::StatusOr<LogFormat> ParseLogFormat(absl::string_view name);
// "debug", "info", "warn", "error": the level's name in a record.
absl::string_view LogLevelName(LogLevel level);

// One key = value of a record. Keys are plain identifiers (letters, digits,
// '_'); values keep their type in JSON (numbers, booleans, strings). A
// non-finite double is written as a string ("nan", "inf", "-inf"), which
// JSON has no number for.
class LogField {
 public:
  LogField(absl::string_view key, absl::string_view value) : key_(key), value_(value) {}
  LogField(absl::string_view key, const char* value)
      : key_(key), value_(absl::string_view(value == nullptr ? "" : value)) {}
  LogField(absl::string_view key, const std::string& value)
      : key_(key), value_(absl::string_view(value)) {}
  LogField(absl::string_view key, bool value) : key_(key), value_(value) {}
  LogField(absl::string_view key, int value) : key_(key), value_(int64_t{value}) {}
  LogField(absl::string_view key, long value) : key_(key), value_(int64_t{value}) {}
  LogField(absl::string_view key, long long value)
      : key_(key), value_(static_cast<int64_t>(value)) {}
  LogField(absl::string_view key, unsigned value) : key_(key), value_(uint64_t{value}) {}
  LogField(absl::string_view key, unsigned long value) : key_(key), value_(uint64_t{value}) {}
  LogField(absl::string_view key, unsigned long long value)
      : key_(key), value_(static_cast<uint64_t>(value)) {}
  LogField(absl::string_view key, double value) : key_(key), value_(value) {}

  absl::string_view key() const { return key_; }
  using Value = std::variant<absl::string_view, bool, int64_t, uint64_t, double>;
  const Value& value() const { return value_; }

 private:
  absl::string_view key_;
  Value value_;
};

struct LogOptions {
  // The program, written in every record ("logger" in JSON, the prefix in text).
  std::string name = "shipctl";
  // Records below it are dropped (the access log is not filtered by level).
  LogLevel level = LogLevel::kInfo;
  // kAuto: text when stderr is a terminal, else JSON.
  LogFormat format = LogFormat::kAuto;
  // The access log: "" none; "-" the main log (stderr); else a file, appended
  // to (created 0640), in the same format as the main log.
  std::string access_log;
};

// Sets up the process's logs; before it is called, records go to stderr as
// text at info and above, named "shipctl". Call it at start, before other
// threads log: it replaces the sinks. UNAVAILABLE when the access log file
// cannot be opened (the logs are then unchanged).
absl::Status InitLogging(const LogOptions& options);

// The format in effect (kJson or kText, never kAuto).
LogFormat CurrentLogFormat();
// Whether a record at `level` would be written.
bool LogEnabled(LogLevel level);

void Log(LogLevel level, absl::string_view message, std::initializer_list<LogField> fields = {});
inline void LogDebug(absl::string_view message, std::initializer_list<LogField> fields = {}) {
  Log(LogLevel::kDebug, message, fields);
}
inline void LogInfo(absl::string_view message, std::initializer_list<LogField> fields = {}) {
  Log(LogLevel::kInfo, message, fields);
}
inline void LogWarning(absl::string_view message, std::initializer_list<LogField> fields = {}) {
  Log(LogLevel::kWarning, message, fields);
}
inline void LogError(absl::string_view message, std::initializer_list<LogField> fields = {}) {
  Log(LogLevel::kError, message, fields);
}

// Whether an access log is configured (callers skip gathering its fields
// when not).
bool AccessLogEnabled();
// One access-log record (message "rpc", level info), when one is configured.
void LogAccess(std::initializer_list<LogField> fields);

// Writes everything buffered (the sinks flush each line; this is for exit).
void FlushLogs();

// The line of one record, without the newline, in `format` (kJson or kText;
// kAuto is taken as kJson). What the sinks write, for tests.
std::string FormatLogRecord(LogFormat format, absl::Time time, LogLevel level,
                            absl::string_view logger, absl::string_view message,
                            absl::Span<const LogField> fields);

}  // namespace shipctl

#endif  // SHIPCTL_COMMON_LOG_H_
