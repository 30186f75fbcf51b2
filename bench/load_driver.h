// The engine of ship_load: many controller sessions stepped against a
// ship_server from a few client threads.
//
// Each worker thread owns a CompletionQueue and a share of the sessions and
// drives them with gRPC's asynchronous API (one Control bidi stream per
// session in stream mode, one async Step call per step in unary mode), so a
// thread multiplexes hundreds of sessions without blocking on any of them.
// Every session has its own simulated ship (sim::BuildWorld of the scenario:
// plant, disturbances, sensor): the reply's `applied` input is held over Ta
// while RK4 advances the plant, and the next pose is measured from it, so the
// server sees a realistic closed loop.
//
// Schedule (rate_hz > 0): open loop. Session i's k-th step is due at
//   start + (i / sessions + k) / rate_hz,
// spreading the sessions evenly over one period. A step is sent when due, or,
// if its predecessor's reply is late, as soon as that reply arrives (a session
// has one step in flight: the next pose needs the previous input). Latency is
// measured from the *scheduled* time, not from the send, so a slow server
// cannot hide queueing delay by slowing the generator down (no coordinated
// omission). With rate_hz = 0 each session sends its next step as soon as
// the previous reply arrives (maximum throughput); latency is then measured
// from the send.
#ifndef SHIPCTL_BENCH_LOAD_DRIVER_H_
#define SHIPCTL_BENCH_LOAD_DRIVER_H_

#include <cstdint>
#include <map>
#include <memory>
#include <string>
#include <vector>

#include "absl/status/status.h"
#include "absl/time/time.h"

#include "client/ship_control_client.h"
#include "shipctl/v1/control_service.grpc.pb.h"
#include "shipctl/sim/v1/scenario.pb.h"

namespace shipctl::bench {

enum class LoadMode { kStream, kUnary };

struct LoadOptions {
  std::string target;  // HOST:PORT (loopback)
  int sessions = 1;
  double rate_hz = 10;     // per session; 0 = as fast as replies come
  double duration_s = 10;  // stepping phase
  double warmup_s = 0;     // first part of the stepping phase, not measured
  LoadMode mode = LoadMode::kStream;
  int threads = 2;        // client worker threads
  int channels = 0;       // gRPC channels (TCP connections); 0 = threads
  sim::v1::Scenario scenario;  // effective; controller + path + world per session
  absl::Duration call_timeout = absl::Seconds(5);  // unary deadline, end-of-run grace
  bool idle = false;                               // create sessions, never step
  // Token and TLS of every channel (its target and call_timeout are the fields above).
  ClientOptions client;
};

struct LoadResult {
  int sessions_created = 0;
  int64_t steps_measured = 0;             // successful steps completed in the measured window
  int64_t steps_total = 0;                // including the warm-up
  double measured_s = 0;                  // length of the measured window
  std::vector<float> latency_us;          // one per measured step (unsorted), from the schedule
  std::vector<float> rtt_us;              // the same steps, from the send
  std::vector<float> send_lag_us;         // paced: send time - scheduled time
  std::map<std::string, int64_t> errors;  // by gRPC status code name
  int64_t streams_opened = 0;
  int64_t late_sends = 0;  // steps sent more than one period after they were due
};

// Name of a gRPC status code ("OK", "UNAVAILABLE", ...).
std::string StatusCodeName(int code);

// The load generator. Phases, so that the caller can sample the server in
// between: Connect, CreateSessions, Run (the stepping phase, or for idle a
// plain wait), CloseSessions.
class LoadDriver {
 public:
  explicit LoadDriver(LoadOptions options);
  ~LoadDriver();

  // Opens `channels` client channels and waits for the first to connect.
  absl::Status Connect();
  // Creates every session (in parallel over the worker threads); failures are
  // counted in errors. Fails only when no session could be created.
  absl::Status CreateSessions();
  // The stepping phase: returns after duration_s (plus the end-of-run grace
  // for replies in flight).
  void Run();
  // Closes the sessions that were created (in parallel); failures counted.
  void CloseSessions();

  const LoadResult& result() const { return result_; }
  const LoadOptions& options() const { return options_; }

  struct Session;
  class Worker;

 private:
  void CountError(const std::string& code, int64_t n = 1);

  LoadOptions options_;
  LoadResult result_;
  std::vector<std::unique_ptr<ShipControlClient>> clients_;
  std::vector<std::unique_ptr<v1::ShipControl::Stub>> stubs_;  // async calls, per channel
  std::vector<std::unique_ptr<Session>> sessions_;
};

}  // namespace shipctl::bench

#endif  // SHIPCTL_BENCH_LOAD_DRIVER_H_
