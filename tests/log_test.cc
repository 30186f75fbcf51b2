// common/log.h: every JSON record is valid JSON with its fields typed, text
// records stay one line, credentials are redacted, the flags' names parse,
// and the access log reaches its file whatever the level.
#include "common/log.h"

#include <sys/stat.h>
#include <unistd.h>

#include <cmath>
#include <fstream>
#include <limits>
#include <regex>
#include <sstream>
#include <string>
#include <vector>

#include "absl/strings/match.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_split.h"
#include "absl/time/civil_time.h"
#include "absl/time/time.h"
#include "google/protobuf/struct.pb.h"
#include "google/protobuf/util/json_util.h"
#include "gtest/gtest.h"

namespace shipctl {
namespace {

const absl::Time kTime = absl::FromCivil(absl::CivilSecond(2026, 12, 22, 7, 53, 31),
                                         absl::UTCTimeZone()) +
                         absl::Microseconds(123456);

google::protobuf::Struct ParseJson(const std::string& line) {
  google::protobuf::Struct out;
  const auto status = google::protobuf::util::JsonStringToMessage(line, &out);
  EXPECT_TRUE(status.ok()) << status.ToString() << "\n" << line;
  return out;
}

std::string Field(const google::protobuf::Struct& s, const std::string& key) {
  auto it = s.fields().find(key);
  return it == s.fields().end() ? "<missing>" : it->second.string_value();
}

TEST(LogTest, AJsonRecordIsValidJsonWithTypedFields) {
  const std::string nasty = "say \"hi\"\\ and\nnew line\ttab \x01 \xc3\xa9";
  const LogField fields[] = {{"session", nasty},
                             {"steps", 42},
                             {"latency_ms", 1.5},
                             {"ok", true},
                             {"bytes", uint64_t{18446744073709551615ull}},
                             {"offset", int64_t{-7}}};
  const std::string line =
      FormatLogRecord(LogFormat::kJson, kTime, LogLevel::kWarning, "ship_server", nasty, fields);
  EXPECT_EQ(line.find('\n'), std::string::npos) << line;
  const google::protobuf::Struct s = ParseJson(line);
  EXPECT_EQ(Field(s, "ts"), "2026-12-22T07:53:31.123456Z");
  EXPECT_EQ(Field(s, "level"), "warn");
  EXPECT_EQ(Field(s, "logger"), "ship_server");
  EXPECT_EQ(Field(s, "msg"), nasty);
  EXPECT_EQ(Field(s, "session"), nasty);
  EXPECT_EQ(s.fields().at("steps").number_value(), 42);
  EXPECT_EQ(s.fields().at("latency_ms").number_value(), 1.5);
  EXPECT_TRUE(s.fields().at("ok").bool_value());
  EXPECT_EQ(s.fields().at("offset").number_value(), -7);
  EXPECT_TRUE(absl::StrContains(line, "\"bytes\":18446744073709551615")) << line;
  // The order: time, level, logger, message, then the fields as given.
  EXPECT_TRUE(absl::StartsWith(line, R"({"ts":"2026-12-22T07:53:31.123456Z","level":"warn",)"))
      << line;
}

TEST(LogTest, NonFiniteNumbersAreStringsInJson) {
  const LogField fields[] = {{"a", std::nan("")},
                             {"b", std::numeric_limits<double>::infinity()},
                             {"c", -std::numeric_limits<double>::infinity()}};
  const google::protobuf::Struct s =
      ParseJson(FormatLogRecord(LogFormat::kJson, kTime, LogLevel::kInfo, "x", "m", fields));
  EXPECT_EQ(Field(s, "a"), "nan");
  EXPECT_EQ(Field(s, "b"), "inf");
  EXPECT_EQ(Field(s, "c"), "-inf");
}

TEST(LogTest, CredentialsAreRedactedInBothFormats) {
  const std::string secret = "s3cr3t-t0ken-value-0123456789";
  const LogField fields[] = {{"token", secret},         {"bearer_token", secret},
                             {"Authorization", secret}, {"db_password", secret},
                             {"client_secret", secret}, {"tokens_file", "/etc/shipctl/tokens"}};
  for (LogFormat format : {LogFormat::kJson, LogFormat::kText}) {
    const std::string line =
        FormatLogRecord(format, kTime, LogLevel::kInfo, "ship_server", "loaded", fields);
    EXPECT_FALSE(absl::StrContains(line, secret)) << line;
    EXPECT_EQ(std::vector<std::string>(absl::StrSplit(line, "[redacted]")).size(), 6u) << line;
    // A path that merely mentions tokens is not a credential.
    EXPECT_TRUE(absl::StrContains(line, "/etc/shipctl/tokens")) << line;
  }
}

TEST(LogTest, ATextRecordIsOneLineWithQuotedValuesWhereNeeded) {
  const LogField fields[] = {{"session", "s-1"},
                             {"error", "no such session \"s-2\""},
                             {"empty", ""},
                             {"eq", "a=b"},
                             {"latency_ms", 2.25}};
  const std::string line = FormatLogRecord(LogFormat::kText, kTime, LogLevel::kInfo, "ship_server",
                                           "two\nlines", fields);
  EXPECT_EQ(line,
            "2026-12-22T07:53:31.123456Z INFO  ship_server: two lines session=s-1 "
            "error=\"no such session \\\"s-2\\\"\" empty=\"\" eq=\"a=b\" latency_ms=2.25");
}

TEST(LogTest, LevelAndFormatNamesParse) {
  EXPECT_EQ(*ParseLogLevel("debug"), LogLevel::kDebug);
  EXPECT_EQ(*ParseLogLevel("INFO"), LogLevel::kInfo);
  EXPECT_EQ(*ParseLogLevel("warn"), LogLevel::kWarning);
  EXPECT_EQ(*ParseLogLevel("warning"), LogLevel::kWarning);
  EXPECT_EQ(*ParseLogLevel("error"), LogLevel::kError);
  EXPECT_EQ(ParseLogLevel("loud").status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(ParseLogLevel("loud").status().message(),
            "unknown log level 'loud' (debug, info, warn, error)");
  EXPECT_EQ(*ParseLogFormat("json"), LogFormat::kJson);
  EXPECT_EQ(*ParseLogFormat("text"), LogFormat::kText);
  EXPECT_EQ(*ParseLogFormat("auto"), LogFormat::kAuto);
  EXPECT_EQ(ParseLogFormat("xml").status().message(),
            "unknown log format 'xml' (auto, json, text)");
}

std::string ReadAll(const std::string& path) {
  std::ifstream in(path);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

TEST(LogTest, TheAccessLogFileGetsEveryRecordWhateverTheLevel) {
  const std::string path = absl::StrCat(::testing::TempDir(), "/log_test_access_", getpid(), ".log");
  std::remove(path.c_str());
  LogOptions options;
  options.name = "log_test";
  options.level = LogLevel::kError;
  options.format = LogFormat::kJson;
  options.access_log = path;
  ASSERT_TRUE(InitLogging(options).ok());
  EXPECT_EQ(CurrentLogFormat(), LogFormat::kJson);
  EXPECT_FALSE(LogEnabled(LogLevel::kWarning));
  EXPECT_TRUE(LogEnabled(LogLevel::kError));
  ASSERT_TRUE(AccessLogEnabled());
  LogAccess({{"method", "Step"}, {"session", "s-1"}, {"code", "OK"}, {"latency_ms", 0.25}});
  LogAccess({{"method", "GetSession"}, {"session", "s-2"}, {"code", "NOT_FOUND"}});
  FlushLogs();
  struct stat st;
  ASSERT_EQ(stat(path.c_str(), &st), 0);
  const mode_t mask = umask(0);
  umask(mask);
  EXPECT_EQ(st.st_mode & 0777, 0640u & ~mask);
  const std::vector<std::string> lines =
      absl::StrSplit(ReadAll(path), '\n', absl::SkipEmpty());
  ASSERT_EQ(lines.size(), 2u);
  const google::protobuf::Struct first = ParseJson(lines[0]);
  EXPECT_EQ(Field(first, "msg"), "rpc");
  EXPECT_EQ(Field(first, "logger"), "log_test");
  EXPECT_EQ(Field(first, "level"), "info");
  EXPECT_EQ(Field(first, "method"), "Step");
  EXPECT_EQ(Field(ParseJson(lines[1]), "code"), "NOT_FOUND");
  const std::regex ts(R"(\d{4}-\d\d-\d\dT\d\d:\d\d:\d\d\.\d{6}Z)");
  EXPECT_TRUE(std::regex_match(Field(first, "ts"), ts)) << lines[0];

  // Back to no access log; a file that cannot be opened is refused and
  // leaves the logs as they were.
  options.access_log = "";
  ASSERT_TRUE(InitLogging(options).ok());
  EXPECT_FALSE(AccessLogEnabled());
  options.access_log = "/nonexistent-dir/access.log";
  const absl::Status bad = InitLogging(options);
  EXPECT_EQ(bad.code(), absl::StatusCode::kUnavailable);
  EXPECT_EQ(bad.message(), "cannot open access log '/nonexistent-dir/access.log'");
  EXPECT_FALSE(AccessLogEnabled());
  EXPECT_FALSE(LogEnabled(LogLevel::kWarning));
  std::remove(path.c_str());
}

}  // namespace
}  // namespace shipctl
