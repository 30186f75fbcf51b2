#include "server/service/process_metrics.h"

#include <fcntl.h>
#include <unistd.h>

#include <condition_variable>
#include <ctime>
#include <filesystem>
#include <fstream>
#include <mutex>
#include <string>
#include <thread>

#include "absl/strings/match.h"
#include "gtest/gtest.h"

namespace shipctl {
namespace {

// A /proc/<pid>/stat line (proc(5)) whose command name has spaces and a ") ".
// utime 300, stime 100, num_threads 7, starttime 5000, rss 2500 pages.
constexpr char kStat[] =
    "4242 (ship (x) srv) S 1 4242 4242 0 -1 4194560 1000 0 0 0 300 100 0 0 20 0 7 0 5000 "
    "123456789 2500 18446744073709551615 1 1 0 0 0 0 0 0 0 0 0 0 17 1 0 0 0 0 0\n";

TEST(ParseProcStatTest, ReadsTheFieldsAfterTheLastParenthesis) {
  absl::StatusOr<ProcStat> stat = ParseProcStat(kStat, /*clock_ticks_per_s=*/100, 4096);
  ASSERT_TRUE(stat.ok()) << stat.status();
  EXPECT_DOUBLE_EQ(stat->cpu_seconds, 4.0);
  EXPECT_DOUBLE_EQ(stat->threads, 7);
  EXPECT_DOUBLE_EQ(stat->start_after_boot_s, 50.0);
  EXPECT_DOUBLE_EQ(stat->resident_bytes, 2500.0 * 4096);
}

TEST(ParseProcStatTest, TruncatedOrGarbledLinesNameTheField) {
  absl::StatusOr<ProcStat> short_line = ParseProcStat("4242 (srv) S 1 4242 4242 0", 100, 4096);
  EXPECT_EQ(short_line.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_TRUE(absl::StrContains(short_line.status().message(), "field 14 (utime)"))
      << short_line.status();

  std::string garbled = kStat;
  garbled.replace(garbled.find(" 2500 "), 6, " lots ");
  absl::StatusOr<ProcStat> bad_rss = ParseProcStat(garbled, 100, 4096);
  EXPECT_EQ(bad_rss.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_TRUE(absl::StrContains(bad_rss.status().message(), "field 24 (rss)")) << bad_rss.status();

  EXPECT_EQ(ParseProcStat("4242 srv S 1", 100, 4096).status().code(),
            absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(ParseProcStat(kStat, 0, 4096).status().code(), absl::StatusCode::kInvalidArgument);
}

TEST(ParseBootTimeTest, FindsTheBtimeLine) {
  absl::StatusOr<double> btime =
      ParseBootTime("cpu  1 2 3\nintr 5\nctxt 9\nbtime 1766380000\nprocesses 77\n");
  ASSERT_TRUE(btime.ok()) << btime.status();
  EXPECT_DOUBLE_EQ(*btime, 1766380000);
  EXPECT_EQ(ParseBootTime("cpu  1 2 3\n").status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(ParseBootTime("btime soon\n").status().code(), absl::StatusCode::kInvalidArgument);
}

TEST(ReadProcessStatsTest, ThisProcess) {
  absl::StatusOr<ProcessStats> before = ReadProcessStats();
  ASSERT_TRUE(before.ok()) << before.status();
  EXPECT_GT(before->resident_bytes, 1 << 20);
  EXPECT_GE(before->cpu_seconds, 0);
  ASSERT_TRUE(before->max_fds.has_value());
  EXPECT_GE(*before->max_fds, before->open_fds);
  // Started before now, and not before the epoch of this test's writing.
  const double now = static_cast<double>(std::time(nullptr));
  EXPECT_LE(before->start_time_seconds, now + 1);
  EXPECT_GT(before->start_time_seconds, 1.7e9);

  // One more descriptor and one more thread show at the next read.
  const int fd = open("/proc/self/stat", O_RDONLY);
  ASSERT_GE(fd, 0);
  std::mutex mu;
  std::condition_variable cv;
  bool done = false;
  std::thread extra([&] {
    std::unique_lock<std::mutex> lock(mu);
    cv.wait(lock, [&] { return done; });
  });
  absl::StatusOr<ProcessStats> after = ReadProcessStats();
  {
    std::lock_guard<std::mutex> lock(mu);
    done = true;
  }
  cv.notify_all();
  extra.join();
  close(fd);
  ASSERT_TRUE(after.ok()) << after.status();
  EXPECT_EQ(after->open_fds, before->open_fds + 1);
  EXPECT_EQ(after->threads, before->threads + 1);
  EXPECT_GE(after->cpu_seconds, before->cpu_seconds);
  EXPECT_EQ(after->start_time_seconds, before->start_time_seconds);
}

TEST(ReadProcessStatsTest, AnUnreadableProcRootNamesTheFile) {
  absl::StatusOr<ProcessStats> stats = ReadProcessStats("/nonexistent-proc");
  EXPECT_FALSE(stats.ok());
  EXPECT_TRUE(absl::StrContains(stats.status().message(), "/nonexistent-proc/self/stat"))
      << stats.status();
}

TEST(ProcessMetricsTest, CollectsTheStandardFamilies) {
  const std::vector<prometheus::MetricFamily> families = ProcessMetrics().Collect();
  std::vector<std::string> names;
  for (const prometheus::MetricFamily& f : families) {
    names.push_back(f.name);
    ASSERT_EQ(f.metric.size(), 1u) << f.name;
    const double v = f.type == prometheus::MetricType::Counter ? f.metric[0].counter.value
                                                               : f.metric[0].gauge.value;
    EXPECT_GE(v, 0) << f.name;
  }
  EXPECT_EQ(names,
            (std::vector<std::string>{"process_cpu_seconds_total", "process_resident_memory_bytes",
                                      "process_open_fds", "process_max_fds",
                                      "process_start_time_seconds", "process_threads"}));
  EXPECT_EQ(families[0].type, prometheus::MetricType::Counter);
  // Without /proc: nothing rather than zeros.
  EXPECT_TRUE(ProcessMetrics("/nonexistent-proc").Collect().empty());
}

}  // namespace
}  // namespace shipctl
