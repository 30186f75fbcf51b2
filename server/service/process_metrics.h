// Process metrics in the standard Prometheus names, read from /proc at
// scrape time (Linux):
//
//   process_cpu_seconds_total      user + system CPU time
//   process_resident_memory_bytes  resident set size
//   process_open_fds               open file descriptors
//   process_max_fds                the soft RLIMIT_NOFILE (left out when unlimited)
//   process_start_time_seconds     start time, seconds since the Unix epoch
//   process_threads                OS threads
#ifndef SHIPCTL_SERVER_SERVICE_PROCESS_METRICS_H_
#define SHIPCTL_SERVER_SERVICE_PROCESS_METRICS_H_

#include <optional>
#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "absl/strings/string_view.h"
#include "prometheus/collectable.h"
#include "prometheus/metric_family.h"

namespace shipctl {

// What /proc/<pid>/stat says, in SI units.
struct ProcStat {
  double cpu_seconds = 0;         // utime + stime
  double resident_bytes = 0;      // rss
  double threads = 0;             // num_threads
  double start_after_boot_s = 0;  // starttime
};

// Parses the one line of /proc/<pid>/stat (proc(5)); the command name may
// contain spaces and parentheses. `clock_ticks_per_s` and `page_bytes` must
// be positive. INVALID_ARGUMENT naming the field when a field is missing or
// not a number.
absl::StatusOr<ProcStat> ParseProcStat(absl::string_view stat, double clock_ticks_per_s,
                                       double page_bytes);

// The `btime` line of /proc/stat: boot time in seconds since the epoch.
// INVALID_ARGUMENT when there is none.
absl::StatusOr<double> ParseBootTime(absl::string_view proc_stat);

struct ProcessStats {
  double cpu_seconds = 0;
  double resident_bytes = 0;
  double open_fds = 0;
  std::optional<double> max_fds;  // none when unlimited
  double start_time_seconds = 0;
  double threads = 0;
};

// This process's figures, now. `proc_root` is where procfs is mounted.
// An error names the file that could not be read or parsed.
absl::StatusOr<ProcessStats> ReadProcessStats(const std::string& proc_root = "/proc");

// The process_* families above, read at each Collect(). When /proc cannot be
// read (not Linux, a restricted sandbox) they are left out rather than made up.
class ProcessMetrics final : public prometheus::Collectable {
 public:
  explicit ProcessMetrics(std::string proc_root = "/proc");
  std::vector<prometheus::MetricFamily> Collect() const override;

 private:
  std::string proc_root_;
};

}  // namespace shipctl

#endif  // SHIPCTL_SERVER_SERVICE_PROCESS_METRICS_H_
