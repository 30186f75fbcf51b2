#include "server/service/process_metrics.h"

#include <sys/resource.h>
#include <unistd.h>

#include <filesystem>
#include <system_error>
#include <utility>

#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_split.h"
#include "absl/strings/strip.h"
#include "common/file.h"

namespace shipctl {
namespace {

// Fields of /proc/<pid>/stat counted from 1 (proc(5)); field 3 is the first
// after the parenthesised command name.
constexpr int kUtime = 14;
constexpr int kStime = 15;
constexpr int kNumThreads = 20;
constexpr int kStartTime = 22;
constexpr int kRss = 24;

}  // namespace

absl::StatusOr<ProcStat> ParseProcStat(absl::string_view stat, double clock_ticks_per_s,
                                       double page_bytes) {
  if (!(clock_ticks_per_s > 0) || !(page_bytes > 0)) {
    return absl::InvalidArgumentError("clock ticks per second and page size must be positive");
  }
  // The command name is "(...)" and may itself contain ") ": the fields start
  // after the last ')'.
  const size_t close = stat.rfind(')');
  if (close == absl::string_view::npos) {
    return absl::InvalidArgumentError("/proc stat: no ')' after the command name");
  }
  const std::vector<absl::string_view> fields =
      absl::StrSplit(stat.substr(close + 1), ' ', absl::SkipWhitespace());
  const auto field = [&fields](int number, const char* name) -> absl::StatusOr<double> {
    const size_t i = static_cast<size_t>(number - 3);
    double value = 0;
    if (i >= fields.size() || !absl::SimpleAtod(absl::StripAsciiWhitespace(fields[i]), &value)) {
      return absl::InvalidArgumentError(
          absl::StrCat("/proc stat: field ", number, " (", name, ") is missing or not a number"));
    }
    return value;
  };
  ProcStat out;
  absl::StatusOr<double> utime = field(kUtime, "utime");
  if (!utime.ok()) return utime.status();
  absl::StatusOr<double> stime = field(kStime, "stime");
  if (!stime.ok()) return stime.status();
  absl::StatusOr<double> threads = field(kNumThreads, "num_threads");
  if (!threads.ok()) return threads.status();
  absl::StatusOr<double> start = field(kStartTime, "starttime");
  if (!start.ok()) return start.status();
  absl::StatusOr<double> rss = field(kRss, "rss");
  if (!rss.ok()) return rss.status();
  out.cpu_seconds = (*utime + *stime) / clock_ticks_per_s;
  out.threads = *threads;
  out.start_after_boot_s = *start / clock_ticks_per_s;
  out.resident_bytes = *rss * page_bytes;
  return out;
}

absl::StatusOr<double> ParseBootTime(absl::string_view proc_stat) {
  for (absl::string_view line : absl::StrSplit(proc_stat, '\n')) {
    if (!absl::ConsumePrefix(&line, "btime ")) continue;
    double btime = 0;
    if (absl::SimpleAtod(absl::StripAsciiWhitespace(line), &btime)) return btime;
    break;
  }
  return absl::InvalidArgumentError("/proc/stat: no 'btime SECONDS' line");
}

absl::StatusOr<ProcessStats> ReadProcessStats(const std::string& proc_root) {
  const std::string stat_path = proc_root + "/self/stat";
  absl::StatusOr<std::string> stat = ReadFile(stat_path);
  if (!stat.ok()) return stat.status();
  absl::StatusOr<ProcStat> parsed = ParseProcStat(*stat, static_cast<double>(sysconf(_SC_CLK_TCK)),
                                                  static_cast<double>(sysconf(_SC_PAGESIZE)));
  if (!parsed.ok()) {
    return absl::InvalidArgumentError(absl::StrCat(stat_path, ": ", parsed.status().message()));
  }
  absl::StatusOr<std::string> system_stat = ReadFile(proc_root + "/stat");
  if (!system_stat.ok()) return system_stat.status();
  absl::StatusOr<double> boot_time = ParseBootTime(*system_stat);
  if (!boot_time.ok()) return boot_time.status();

  const std::string fd_dir = proc_root + "/self/fd";
  std::error_code error;
  double open_fds = 0;
  for (std::filesystem::directory_iterator it(fd_dir, error), end; !error && it != end;
       it.increment(error)) {
    ++open_fds;
  }
  if (error) return absl::NotFoundError(absl::StrCat("cannot list '", fd_dir, "'"));
  // The iterator's own descriptor was open while it listed the directory.
  if (open_fds > 0) --open_fds;

  ProcessStats out;
  out.cpu_seconds = parsed->cpu_seconds;
  out.resident_bytes = parsed->resident_bytes;
  out.threads = parsed->threads;
  out.start_time_seconds = *boot_time + parsed->start_after_boot_s;
  out.open_fds = open_fds;
  rlimit limit{};
  if (getrlimit(RLIMIT_NOFILE, &limit) == 0 && limit.rlim_cur != RLIM_INFINITY) {
    out.max_fds = static_cast<double>(limit.rlim_cur);
  }
  return out;
}

ProcessMetrics::ProcessMetrics(std::string proc_root) : proc_root_(std::move(proc_root)) {}

std::vector<prometheus::MetricFamily> ProcessMetrics::Collect() const {
  std::vector<prometheus::MetricFamily> out;
  absl::StatusOr<ProcessStats> stats = ReadProcessStats(proc_root_);
  if (!stats.ok()) return out;
  const auto add = [&out](const char* name, const char* help, prometheus::MetricType type,
                          double value) {
    prometheus::MetricFamily family;
    family.name = name;
    family.help = help;
    family.type = type;
    prometheus::ClientMetric sample;
    if (type == prometheus::MetricType::Counter) {
      sample.counter.value = value;
    } else {
      sample.gauge.value = value;
    }
    family.metric.push_back(std::move(sample));
    out.push_back(std::move(family));
  };
  using prometheus::MetricType;
  add("process_cpu_seconds_total", "Total user and system CPU time spent in seconds",
      MetricType::Counter, stats->cpu_seconds);
  add("process_resident_memory_bytes", "Resident memory size in bytes", MetricType::Gauge,
      stats->resident_bytes);
  add("process_open_fds", "Number of open file descriptors", MetricType::Gauge, stats->open_fds);
  if (stats->max_fds.has_value()) {
    add("process_max_fds", "Maximum number of open file descriptors", MetricType::Gauge,
        *stats->max_fds);
  }
  add("process_start_time_seconds", "Start time of the process since unix epoch in seconds",
      MetricType::Gauge, stats->start_time_seconds);
  add("process_threads", "Number of OS threads in the process", MetricType::Gauge, stats->threads);
  return out;
}

}  // namespace shipctl
