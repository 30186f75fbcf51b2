// ship_load: a load generator for ship_server.
//
//   ship_load --server=127.0.0.1:50051 --sessions=1000 --rate_hz=10 --duration_s=60
//             --mode=stream --server_pid=$(pidof ship_server) --report_json=out/load.json
//   ship_load --spawn_server=build/server/ship_server --sessions=1 --rate_hz=0 --duration_s=10
//
// Creates --sessions sessions (the --scenario's controller and path), steps
// each at --rate_hz with its own simulated ship (bench/load_driver.h: open-loop
// schedule, latency from the scheduled send time), then closes them. Reports
// on stdout and, with --report_json, as JSON with the keys
//   steps_per_s, latency_us {p50, p99, p999, max}, errors {CODE: count},
//   server_cpu_s, server_rss_kib {start, end, max}
// and a "run" object with the configuration and derived figures. The server's
// CPU is utime + stime of /proc/PID/stat over the stepping phase; its RSS is
// VmRSS of /proc/PID/status at the start and end of that phase and the largest
// value sampled (every 100 ms) during it. --idle creates the sessions and
// never steps them: run.rss_per_session_kib is then the RSS growth per session.
//
// Only loopback targets are accepted, and every phase is bounded in time.
// Exit status: 0 clean run, 1 set-up failure or the run counted errors (or
// completed no step), 2 bad flags.
#include <signal.h>
#include <sys/resource.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <memory>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include "absl/flags/flag.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "absl/strings/str_split.h"
#include "common/command_line.h"

#include "bench/closed_loop.h"
#include "bench/load_driver.h"
#include "bench/proc_stats.h"
#include "client/client_flags.h"

ABSL_FLAG(std::string, server, "", "ship_server address HOST:PORT (loopback only)");
ABSL_FLAG(int, sessions, 1, "Number of sessions");
ABSL_FLAG(double, rate_hz, 10, "Steps per second per session; 0 = as fast as replies come");
ABSL_FLAG(double, duration_s, 10, "Length of the stepping phase, s (max 3600)");
ABSL_FLAG(double, warmup_s, 0, "Initial part of the stepping phase not measured, s");
ABSL_FLAG(std::string, mode, "stream", "stream (Control bidi stream) | unary (Step RPC)");
ABSL_FLAG(int, threads, 2, "Client worker threads (each multiplexes its sessions)");
ABSL_FLAG(int, channels, 0, "gRPC channels = TCP connections (0: one per thread)");
ABSL_FLAG(int, server_pid, 0, "Sample this process's CPU and RSS from /proc (0: none)");
ABSL_FLAG(std::string, report_json, "", "Write the report as JSON here");
ABSL_FLAG(std::string, scenario, "", "Scenario file (default: sim/scenarios/paper.textproto)");
ABSL_FLAG(bool, idle, false, "Create the sessions, hold them for --duration_s, never step");
ABSL_FLAG(double, timeout_s, 5, "Deadline of unary calls and end-of-run grace, s");
ABSL_FLAG(std::string, spawn_server, "",
          "Start this ship_server binary on 127.0.0.1:0 for the run (overrides --server and "
          "--server_pid) and stop it (SIGTERM) at the end");
ABSL_FLAG(std::string, spawn_server_args, "", "Extra space-separated flags for --spawn_server");

namespace {

using shipctl::bench::LoadDriver;
using shipctl::bench::LoadMode;
using shipctl::bench::LoadOptions;
using shipctl::bench::ProcSample;
using shipctl::bench::ProcSampler;

int Fail(const std::string& message, int code = shipctl::kExitUsage) {
  std::fprintf(stderr, "ship_load: %s\n", message.c_str());
  return code;
}

bool IsLoopbackTarget(const std::string& target) {
  std::string host = target;
  if (host.rfind("ipv4:", 0) == 0) host = host.substr(5);
  if (host.rfind("ipv6:", 0) == 0) host = host.substr(5);
  if (host.rfind("dns:///", 0) == 0) host = host.substr(7);
  if (!host.empty() && host[0] == '[') {
    const size_t close = host.find(']');
    if (close == std::string::npos) return false;
    host = host.substr(1, close - 1);
  } else {
    const size_t colon = host.rfind(':');
    if (colon == std::string::npos) return false;
    host = host.substr(0, colon);
  }
  return host == "localhost" || host.rfind("127.", 0) == 0 || host == "::1" ||
         host.rfind("::ffff:127.", 0) == 0;
}

// A ship_server started for the run.
struct SpawnedServer {
  pid_t pid = -1;
  std::string address;
  std::string port_file;

  ~SpawnedServer() { Stop(); }
  void Stop() {
    if (pid <= 0) return;
    kill(pid, SIGTERM);
    for (int i = 0; i < 100; ++i) {  // up to 10 s for the drain
      if (waitpid(pid, nullptr, WNOHANG) == pid) {
        pid = -1;
        break;
      }
      std::this_thread::sleep_for(std::chrono::milliseconds(100));
    }
    if (pid > 0) {
      kill(pid, SIGKILL);
      waitpid(pid, nullptr, 0);
      pid = -1;
    }
    std::remove(port_file.c_str());
  }
};

absl::Status Spawn(const std::string& binary, const std::string& extra, SpawnedServer* server) {
  server->port_file = absl::StrCat("/tmp/ship_load.", getpid(), ".port");
  std::remove(server->port_file.c_str());
  std::vector<std::string> args = {binary, "--listen=127.0.0.1:0",
                                   "--port_file=" + server->port_file};
  for (absl::string_view a : absl::StrSplit(extra, ' ', absl::SkipEmpty())) args.emplace_back(a);
  const pid_t pid = fork();
  if (pid < 0) return absl::InternalError("fork failed");
  if (pid == 0) {
    std::vector<char*> argv;
    for (std::string& a : args) argv.push_back(a.data());
    argv.push_back(nullptr);
    execv(binary.c_str(), argv.data());
    _exit(127);
  }
  server->pid = pid;
  for (int i = 0; i < 200; ++i) {  // up to 20 s
    std::ifstream in(server->port_file);
    std::string line;
    if (in && std::getline(in, line) && !line.empty()) {
      server->address = line;
      return absl::OkStatus();
    }
    if (waitpid(pid, nullptr, WNOHANG) == pid) {
      server->pid = -1;
      return absl::UnavailableError(absl::StrCat(binary, " exited before serving"));
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(100));
  }
  return absl::DeadlineExceededError("ship_server did not write its port file within 20 s");
}

// Nearest-rank percentile of sorted samples.
double Percentile(const std::vector<float>& sorted, double p) {
  if (sorted.empty()) return 0;
  const double rank = std::ceil(p * static_cast<double>(sorted.size()));
  const size_t i = rank < 1 ? 0 : std::min(sorted.size(), static_cast<size_t>(rank)) - 1;
  return sorted[i];
}

double ClientCpuSeconds() {
  rusage ru{};
  getrusage(RUSAGE_SELF, &ru);
  return static_cast<double>(ru.ru_utime.tv_sec + ru.ru_stime.tv_sec) +
         1e-6 * static_cast<double>(ru.ru_utime.tv_usec + ru.ru_stime.tv_usec);
}

std::string Num(double v) { return absl::StrFormat("%.6g", v); }

}  // namespace

int main(int argc, char** argv) {
  const shipctl::ParsedCommandLine cl = shipctl::ParseCommandLineOrExit(
      "ship_load",
      "Load generator for ship_server.\n"
      "  ship_load --server=127.0.0.1:PORT --sessions=S --rate_hz=R --duration_s=T "
      "--mode=stream|unary [--server_pid=PID] [--report_json=FILE]\n"
      "exit 1 also when the run counted errors or completed no step",
      argc, argv);
  if (!cl.positional.empty()) {
    return Fail(absl::StrCat("unexpected argument '", cl.positional[0], "' (see --help)"));
  }

  LoadOptions o;
  o.sessions = absl::GetFlag(FLAGS_sessions);
  o.rate_hz = absl::GetFlag(FLAGS_rate_hz);
  o.duration_s = absl::GetFlag(FLAGS_duration_s);
  o.warmup_s = absl::GetFlag(FLAGS_warmup_s);
  o.threads = absl::GetFlag(FLAGS_threads);
  o.channels = absl::GetFlag(FLAGS_channels);
  o.idle = absl::GetFlag(FLAGS_idle);
  shipctl::ApplyClientSecurityFlags(&o.client);  // --token, --tls_*
  const double timeout_s = absl::GetFlag(FLAGS_timeout_s);
  const std::string mode = absl::GetFlag(FLAGS_mode);
  if (mode == "stream") {
    o.mode = LoadMode::kStream;
  } else if (mode == "unary") {
    o.mode = LoadMode::kUnary;
  } else {
    return Fail("--mode must be stream or unary");
  }
  if (o.sessions < 1 || o.sessions > 100000) return Fail("--sessions must be in 1..100000");
  if (!(o.rate_hz >= 0) || o.rate_hz > 10000) return Fail("--rate_hz must be in [0, 10000]");
  if (!(o.duration_s > 0) || o.duration_s > 3600) return Fail("--duration_s must be in (0, 3600]");
  if (!(o.warmup_s >= 0) || o.warmup_s >= o.duration_s) {
    return Fail("--warmup_s must be >= 0 and < --duration_s");
  }
  if (o.threads < 1 || o.threads > 64) return Fail("--threads must be in 1..64");
  if (o.channels < 0 || o.channels > 256) return Fail("--channels must be in 0..256");
  if (!(timeout_s > 0) || timeout_s > 60) return Fail("--timeout_s must be in (0, 60]");
  o.call_timeout = absl::Seconds(timeout_s);

  std::string scenario_path = absl::GetFlag(FLAGS_scenario);
  if (scenario_path.empty()) scenario_path = shipctl::bench::DefaultScenarioPath();
  absl::StatusOr<shipctl::sim::v1::Scenario> scenario =
      shipctl::bench::LoadEffectiveScenario(scenario_path);
  if (!scenario.ok()) return Fail(std::string(scenario.status().message()));
  o.scenario = *std::move(scenario);

  SpawnedServer spawned;
  int server_pid = absl::GetFlag(FLAGS_server_pid);
  o.target = absl::GetFlag(FLAGS_server);
  if (const std::string bin = absl::GetFlag(FLAGS_spawn_server); !bin.empty()) {
    if (absl::Status s = Spawn(bin, absl::GetFlag(FLAGS_spawn_server_args), &spawned); !s.ok()) {
      return Fail(std::string(s.message()), shipctl::kExitFailure);
    }
    o.target = spawned.address;
    server_pid = spawned.pid;
  }
  if (o.target.empty()) return Fail("--server=HOST:PORT (or --spawn_server=BIN) is required");
  if (!IsLoopbackTarget(o.target)) return Fail("only loopback targets are allowed: " + o.target);

  ProcSampler sampler(server_pid, 100);
  auto driver_ptr = std::make_unique<LoadDriver>(o);
  LoadDriver& driver = *driver_ptr;
  if (absl::Status s = driver.Connect(); !s.ok()) {
    return Fail(absl::StrCat("connect ", o.target, ": ", s.message()), shipctl::kExitFailure);
  }
  const ProcSample before_create = sampler.Now();
  const auto create_start = std::chrono::steady_clock::now();
  if (absl::Status s = driver.CreateSessions(); !s.ok())
    return Fail(std::string(s.message()), shipctl::kExitFailure);
  const double create_s =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - create_start).count();
  // Let the allocator settle before the baseline of the stepping phase.
  const ProcSample start = sampler.Now();
  sampler.ResetMax();
  sampler.Now();
  const double client_cpu_start = ClientCpuSeconds();
  const int64_t cs_start = server_pid > 0 ? shipctl::bench::ContextSwitches(server_pid) : -1;
  // The end of the stepping phase is sampled just before the streams (and the
  // server threads that serve them) end: context switches are counted per
  // live thread, and the RSS is that of the loaded server.
  int64_t cs_end = -1;
  ProcSample end;
  std::thread end_probe;
  if (server_pid > 0) {
    const auto probe_at = std::chrono::steady_clock::now() +
                          std::chrono::duration_cast<std::chrono::steady_clock::duration>(
                              std::chrono::duration<double>(std::max(0.0, o.duration_s - 0.05)));
    end_probe = std::thread([&cs_end, &end, &sampler, probe_at, server_pid] {
      std::this_thread::sleep_until(probe_at);
      cs_end = shipctl::bench::ContextSwitches(server_pid);
      end = sampler.Now();
    });
  }
  driver.Run();
  if (end_probe.joinable()) end_probe.join();
  const int64_t rss_max = sampler.max_rss_kib();
  // RSS once per second of the stepping phase, and at the end of the warm-up
  // (flatness: end against after-warm-up).
  std::string rss_series = "[";
  int64_t rss_after_warmup = -1;
  {
    double next = 0;
    for (const auto& [t, kib] : sampler.series()) {
      if (rss_after_warmup < 0 && t >= o.warmup_s) rss_after_warmup = kib;
      if (t + 1e-9 < next) continue;
      absl::StrAppend(&rss_series, rss_series.size() > 1 ? ", " : "", kib);
      next += 1.0;
    }
  }
  rss_series += "]";
  const double client_cpu_s = ClientCpuSeconds() - client_cpu_start;
  driver.CloseSessions();
  const ProcSample after_close = sampler.Now();

  const shipctl::bench::LoadResult r = driver.result();
  std::vector<float> lat = r.latency_us;
  std::sort(lat.begin(), lat.end());
  const double steps_per_s =
      r.measured_s > 0 ? static_cast<double>(r.steps_measured) / r.measured_s : 0;
  const double p50 = Percentile(lat, 0.5), p99 = Percentile(lat, 0.99),
               p999 = Percentile(lat, 0.999), pmax = lat.empty() ? 0 : lat.back();
  std::vector<float> rtt = r.rtt_us, lag = r.send_lag_us;
  std::sort(rtt.begin(), rtt.end());
  std::sort(lag.begin(), lag.end());
  const auto dist_json = [](const std::vector<float>& v) {
    return absl::StrCat("{\"p50\": ", Num(Percentile(v, 0.5)),
                        ", \"p99\": ", Num(Percentile(v, 0.99)),
                        ", \"p999\": ", Num(Percentile(v, 0.999)),
                        ", \"max\": ", Num(v.empty() ? 0 : v.back()), "}");
  };
  const bool sampled = sampler.enabled();
  const double server_cpu_s = end.cpu_s - start.cpu_s;
  int64_t error_total = 0;
  for (const auto& [code, count] : r.errors) error_total += count;

  std::string errors_json = "{";
  for (const auto& [code, count] : r.errors) {
    if (errors_json.size() > 1) errors_json += ", ";
    absl::StrAppend(&errors_json, "\"", code, "\": ", count);
  }
  errors_json += "}";
  const double per_session =
      r.sessions_created > 0
          ? static_cast<double>(start.rss_kib - before_create.rss_kib) / r.sessions_created
          : 0;
  std::string json = absl::StrCat(
      "{\n  \"steps_per_s\": ", Num(steps_per_s), ",\n  \"latency_us\": {\"p50\": ", Num(p50),
      ", \"p99\": ", Num(p99), ", \"p999\": ", Num(p999), ", \"max\": ", Num(pmax),
      "},\n  \"errors\": ", errors_json,
      ",\n  \"server_cpu_s\": ", sampled ? Num(server_cpu_s) : "null", ",\n  \"server_rss_kib\": ",
      sampled ? absl::StrCat("{\"start\": ", start.rss_kib, ", \"end\": ", end.rss_kib,
                             ", \"max\": ", rss_max, "}")
              : "null",
      ",\n  \"run\": {\"target\": \"", o.target, "\", \"mode\": \"", mode,
      "\", \"sessions\": ", o.sessions, ", \"sessions_created\": ", r.sessions_created,
      ", \"rate_hz\": ", Num(o.rate_hz), ", \"duration_s\": ", Num(o.duration_s),
      ", \"warmup_s\": ", Num(o.warmup_s), ", \"idle\": ", o.idle ? "true" : "false",
      ", \"threads\": ", o.threads, ", \"channels\": ", o.channels > 0 ? o.channels : o.threads,
      ", \"latency_origin\": \"", o.rate_hz > 0 ? "scheduled" : "sent", "\", \"scenario\": \"",
      scenario_path, "\", \"steps_measured\": ", r.steps_measured,
      ", \"steps_total\": ", r.steps_total, ", \"measured_s\": ", Num(r.measured_s),
      ", \"target_steps_per_s\": ", Num(o.idle ? 0.0 : o.rate_hz * o.sessions),
      ", \"late_sends\": ", r.late_sends, ", \"rtt_us\": ", dist_json(rtt),
      ", \"send_lag_us\": ", dist_json(lag), ", \"streams_opened\": ", r.streams_opened,
      ", \"error_total\": ", error_total, ", \"create_s\": ", Num(create_s),
      ", \"client_cpu_s\": ", Num(client_cpu_s), ", \"server_cpu_us_per_step\": ",
      sampled && r.steps_total > 0 ? Num(1e6 * server_cpu_s / static_cast<double>(r.steps_total))
                                   : "null",
      ", \"server_user_s\": ", sampled ? Num(end.user_s - start.user_s) : "null",
      ", \"server_sys_s\": ", sampled ? Num(end.sys_s - start.sys_s) : "null",
      ", \"server_threads_end\": ", end.threads, ", \"server_ctx_switches_per_step\": ",
      cs_start >= 0 && cs_end >= 0 && r.steps_total > 0
          ? Num(static_cast<double>(cs_end - cs_start) / static_cast<double>(r.steps_total))
          : "null",
      ", \"rss_after_warmup_kib\": ", rss_after_warmup, ", \"rss_series_kib_1hz\": ", rss_series,
      ", \"rss_before_create_kib\": ", before_create.rss_kib,
      ", \"rss_after_create_kib\": ", start.rss_kib,
      ", \"rss_after_close_kib\": ", after_close.rss_kib,
      ", \"rss_per_session_kib\": ", sampled ? Num(per_session) : "null", "}\n}\n");

  std::printf("ship_load: %s, %d sessions (%d created) x %g Hz, %g s (%g s measured), %s\n",
              mode.c_str(), o.sessions, r.sessions_created, o.rate_hz, o.duration_s, r.measured_s,
              o.idle ? "idle" : "stepping");
  std::printf("  steps_per_s   %.1f  (target %.1f; %lld measured steps)\n", steps_per_s,
              o.idle ? 0.0 : o.rate_hz * o.sessions, static_cast<long long>(r.steps_measured));
  std::printf("  latency_us    p50 %.1f  p99 %.1f  p999 %.1f  max %.1f  (from %s time)\n", p50, p99,
              p999, pmax, o.rate_hz > 0 ? "scheduled" : "send");
  std::printf(
      "  rtt_us        p50 %.1f  p99 %.1f  p999 %.1f  (from send; send lag p50 %.1f  p99 %.1f)\n",
      Percentile(rtt, 0.5), Percentile(rtt, 0.99), Percentile(rtt, 0.999), Percentile(lag, 0.5),
      Percentile(lag, 0.99));
  std::printf("  errors        %s\n", errors_json.c_str());
  if (sampled) {
    std::printf(
        "  server_cpu_s  %.3f  (%.1f us/step; user %.3f, sys %.3f; %lld threads)\n", server_cpu_s,
        r.steps_total > 0 ? 1e6 * server_cpu_s / static_cast<double>(r.steps_total) : 0.0,
        end.user_s - start.user_s, end.sys_s - start.sys_s, static_cast<long long>(end.threads));
    std::printf(
        "  server_rss    start %lld  end %lld  max %lld KiB  (before create %lld; "
        "%.1f KiB/session)\n",
        static_cast<long long>(start.rss_kib), static_cast<long long>(end.rss_kib),
        static_cast<long long>(rss_max), static_cast<long long>(before_create.rss_kib),
        per_session);
  }
  std::printf("  client_cpu_s  %.3f\n", client_cpu_s);
  if (const std::string path = absl::GetFlag(FLAGS_report_json); !path.empty()) {
    std::ofstream out(path);
    out << json;
    if (!out) return Fail("cannot write " + path, shipctl::kExitFailure);
  }
  driver_ptr.reset();  // close the channels before the server drains
  spawned.Stop();
  // Non-zero when the run was not clean, for scripts and the CTest smoke run.
  if (error_total > 0 || (!o.idle && r.steps_total == 0)) return shipctl::kExitFailure;
  return shipctl::kExitOk;
}
