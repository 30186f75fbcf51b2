#include "bench/proc_stats.h"

#include <dirent.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <fstream>
#include <sstream>
#include <string>

#include "absl/strings/str_cat.h"

namespace shipctl::bench {

absl::StatusOr<ProcSample> SampleProcess(int pid) {
  ProcSample s;
  {
    std::ifstream stat(absl::StrCat("/proc/", pid, "/stat"));
    std::string line;
    if (!stat || !std::getline(stat, line)) {
      return absl::NotFoundError(absl::StrCat("cannot read /proc/", pid, "/stat"));
    }
    // The command name (field 2) is parenthesised and may contain spaces:
    // fields are counted from the last ')'. utime, stime are fields 14, 15.
    const size_t close = line.rfind(')');
    if (close == std::string::npos) return absl::InternalError("malformed /proc/PID/stat");
    std::istringstream rest(line.substr(close + 1));
    std::string field;
    unsigned long long utime = 0, stime = 0;
    for (int i = 3; i <= 15 && rest >> field; ++i) {
      if (i == 14) utime = std::stoull(field);
      if (i == 15) stime = std::stoull(field);
    }
    const double tick = static_cast<double>(sysconf(_SC_CLK_TCK));
    s.user_s = static_cast<double>(utime) / tick;
    s.sys_s = static_cast<double>(stime) / tick;
    s.cpu_s = s.user_s + s.sys_s;
  }
  std::ifstream status(absl::StrCat("/proc/", pid, "/status"));
  std::string line;
  while (std::getline(status, line)) {
    if (line.rfind("VmRSS:", 0) == 0) s.rss_kib = std::stoll(line.substr(6));
    if (line.rfind("Threads:", 0) == 0) s.threads = std::stoll(line.substr(8));
  }
  return s;
}

int64_t ContextSwitches(int pid) {
  const std::string dir = absl::StrCat("/proc/", pid, "/task");
  DIR* d = opendir(dir.c_str());
  if (d == nullptr) return -1;
  int64_t total = 0;
  while (dirent* e = readdir(d)) {
    if (e->d_name[0] == '.') continue;
    std::ifstream status(absl::StrCat(dir, "/", e->d_name, "/status"));
    std::string line;
    while (std::getline(status, line)) {
      if (line.rfind("voluntary_ctxt_switches:", 0) == 0) total += std::stoll(line.substr(24));
      if (line.rfind("nonvoluntary_ctxt_switches:", 0) == 0) total += std::stoll(line.substr(27));
    }
  }
  closedir(d);
  return total;
}

ProcSampler::ProcSampler(int pid, int period_ms) : pid_(pid), period_ms_(period_ms) {
  if (pid_ > 0) thread_ = std::thread([this] { Loop(); });
}

ProcSampler::~ProcSampler() {
  stop_.store(true);
  if (thread_.joinable()) thread_.join();
}

ProcSample ProcSampler::Now() {
  if (pid_ <= 0) return {};
  absl::StatusOr<ProcSample> s = SampleProcess(pid_);
  if (!s.ok()) return {};
  std::lock_guard<std::mutex> lock(mu_);
  max_rss_kib_ = std::max(max_rss_kib_, s->rss_kib);
  return *s;
}

void ProcSampler::ResetMax() {
  std::lock_guard<std::mutex> lock(mu_);
  max_rss_kib_ = 0;
  series_.clear();
  series_start_ = std::chrono::steady_clock::now();
}

std::vector<std::pair<double, int64_t>> ProcSampler::series() {
  std::lock_guard<std::mutex> lock(mu_);
  return series_;
}

int64_t ProcSampler::max_rss_kib() {
  std::lock_guard<std::mutex> lock(mu_);
  return max_rss_kib_;
}

void ProcSampler::Loop() {
  while (!stop_.load()) {
    const ProcSample s = Now();
    if (s.rss_kib > 0) {
      std::lock_guard<std::mutex> lock(mu_);
      series_.emplace_back(
          std::chrono::duration<double>(std::chrono::steady_clock::now() - series_start_).count(),
          s.rss_kib);
    }
    // Short sleeps so that the destructor does not wait a whole period.
    for (int waited = 0; waited < period_ms_ && !stop_.load(); waited += 10) {
      std::this_thread::sleep_for(std::chrono::milliseconds(std::min(10, period_ms_ - waited)));
    }
  }
}

}  // namespace shipctl::bench
