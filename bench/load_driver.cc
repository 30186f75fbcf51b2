#include "bench/load_driver.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <condition_variable>
#include <mutex>
#include <queue>
#include <thread>
#include <utility>

#include "absl/status/status.h"
#include "absl/strings/str_cat.h"
#include "common/status_mapping.h"
#include "config/config_convert.h"
#include <grpcpp/grpcpp.h>

#include "sim/scenario.h"

namespace shipctl::bench {

using Clock = std::chrono::steady_clock;

std::string StatusCodeName(int code) {
  const absl::string_view name = CanonicalCodeName(code);
  return name.empty() ? absl::StrCat("CODE_", code) : std::string(name);
}

namespace {

enum class Op { kStart, kWrite, kRead, kWritesDone, kFinish, kUnary };
constexpr int kOps = 6;
// A session that failed this many times in a row is given up.
constexpr int kMaxConsecutiveErrors = 10;

Clock::duration Seconds(double s) {
  return std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(s));
}

}  // namespace

struct LoadDriver::Session {
  struct Tag {
    Session* session;
    Op op;
  };
  enum class Phase { kNone, kStarting, kReady, kFinishing, kDone };

  int index = 0;  // global, 0..sessions-1
  std::string id;
  sim::World world;
  v1::ShipControl::Stub* stub = nullptr;

  // Closed loop.
  uint64_t seq = 0;
  double t = 0;
  bool in_flight = false;         // req built for (seq, t); its reply not received yet
  bool due = false;               // the next step may be sent
  Clock::time_point next_due{};   // schedule of the next step (rate > 0)
  Clock::time_point scheduled{};  // schedule of the step in flight
  Clock::time_point sent{};
  Clock::time_point retry_after{};
  bool measured = false;  // the step in flight is inside the measured window
  v1::StepRequest req;
  v1::StepReply reply;

  // Call state.
  Phase phase = Phase::kNone;
  std::unique_ptr<grpc::ClientContext> ctx;
  std::unique_ptr<grpc::ClientAsyncReaderWriter<v1::StepRequest, v1::StepReply>> stream;
  std::unique_ptr<grpc::ClientAsyncResponseReader<v1::StepReply>> unary;
  grpc::Status status;
  bool write_pending = false, read_pending = false, unary_pending = false;
  bool broken = false;     // the stream failed; finish it once no op is pending
  bool cancelled = false;  // cancelled by the end-of-run grace
  int consecutive_errors = 0;
  bool give_up = false;  // too many errors in a row (or the plant failed): no more steps
  Tag tags[kOps];

  Session() {
    for (int i = 0; i < kOps; ++i) tags[i] = Tag{this, static_cast<Op>(i)};
  }
  void* tag(Op op) { return &tags[static_cast<int>(op)]; }
};

// A worker: two threads around one CompletionQueue. The completion thread
// blocks in cq.Next() and handles every event the moment it arrives (so the
// reply time is taken without timer slack); the timer thread sleeps on a
// condition variable until the next step is due (steady clock, precise to
// tens of microseconds, unlike the millisecond-rounded deadline of
// CompletionQueue::AsyncNext) and sends it. One mutex guards the worker's
// state; the gRPC calls it issues do not block.
class LoadDriver::Worker {
 public:
  Worker(const LoadOptions& options, std::vector<Session*> sessions, Clock::time_point start)
      : options_(options), sessions_(std::move(sessions)), start_(start) {
    period_ = paced() ? Seconds(1.0 / options_.rate_hz) : Clock::duration::zero();
    measure_start_ = start_ + Seconds(options_.warmup_s);
    end_ = start_ + Seconds(options_.duration_s);
    stop_deadline_ = end_ + std::chrono::duration_cast<Clock::duration>(
                                absl::ToChronoNanoseconds(options_.call_timeout));
    for (Session* s : sessions_) {
      s->next_due =
          paced() ? start_ + Seconds(static_cast<double>(s->index) /
                                     static_cast<double>(options_.sessions) / options_.rate_hz)
                  : start_;
      heap_.push({s->next_due, s});
    }
    const double expected =
        (paced() ? options_.rate_hz * static_cast<double>(sessions_.size()) : 20000.0) *
        (options_.duration_s + 1);
    const size_t reserve = static_cast<size_t>(std::min(3e7, expected));
    latency_.reserve(reserve);
    rtt_.reserve(reserve);
    send_lag_.reserve(paced() ? reserve : 0);
  }

  void Run() {
    std::thread completions([this] { CompletionLoop(); });
    TimerLoop();
    completions.join();
  }

  // Results of this worker (valid after Run).
  std::vector<float> latency_, rtt_, send_lag_;
  std::map<std::string, int64_t> errors_;
  int64_t steps_measured_ = 0, steps_total_ = 0, streams_opened_ = 0, late_sends_ = 0;

 private:
  using Entry = std::pair<Clock::time_point, Session*>;
  struct Later {
    bool operator()(const Entry& a, const Entry& b) const { return a.first > b.first; }
  };

  bool paced() const { return options_.rate_hz > 0; }
  bool streaming() const { return options_.mode == LoadMode::kStream; }

  void CompletionLoop() {
    void* tag = nullptr;
    bool ok = false;
    while (cq_.Next(&tag, &ok)) {
      std::lock_guard<std::mutex> lock(mu_);
      --pending_;
      Handle(static_cast<Session::Tag*>(tag), ok);
      MaybeShutdown();
    }
  }

  void TimerLoop() {
    std::unique_lock<std::mutex> lock(mu_);
    bool cancelled = false;
    while (!shutdown_) {
      const Clock::time_point now = Clock::now();
      if (!stopping_ && now >= end_) {
        stopping_ = true;
        for (Session* s : sessions_) BeginClose(s);
        MaybeShutdown();
        continue;
      }
      if (!stopping_) {
        while (!heap_.empty() && heap_.top().first <= now) {
          Session* s = heap_.top().second;
          const Clock::time_point when = heap_.top().first;
          heap_.pop();
          if (when >= s->next_due) s->due = true;  // not a stale retry wake-up
          MaybeSend(s, Clock::now());
        }
      } else if (!cancelled && now >= stop_deadline_) {
        // End-of-run grace over: cancel what is still in flight.
        cancelled = true;
        for (Session* s : sessions_) {
          if (s->ctx != nullptr && s->phase != Session::Phase::kDone) {
            s->cancelled = true;
            s->ctx->TryCancel();
          }
        }
      }
      Clock::time_point wake = now + std::chrono::milliseconds(100);
      if (!stopping_) {
        wake = std::min(wake, end_);
        if (!heap_.empty()) wake = std::min(wake, heap_.top().first);
      } else if (!cancelled) {
        wake = std::min(wake, stop_deadline_);
      }
      timer_wake_ = wake;
      cv_.wait_until(lock, wake);
    }
  }

  // Once stopping and everything is closed, ends the completion thread.
  void MaybeShutdown() {
    if (!stopping_ || shutdown_ || pending_ != 0) return;
    for (const Session* s : sessions_) {
      if (s->phase != Session::Phase::kDone) return;
    }
    shutdown_ = true;
    cq_.Shutdown();
    cv_.notify_all();
  }

  void Schedule(Session* s, Clock::time_point when) {
    heap_.push({when, s});
    if (when < timer_wake_) {
      timer_wake_ = when;
      cv_.notify_all();
    }
  }

  void Error(const std::string& code) { ++errors_[code]; }

  // Per-session calls carry the routing header (kSessionHeader), as the
  // client library's do.
  std::unique_ptr<grpc::ClientContext> NewContext(bool deadline, const std::string& session_id) {
    auto ctx = std::make_unique<grpc::ClientContext>();
    if (deadline) {
      ctx->set_deadline(std::chrono::system_clock::now() +
                        absl::ToChronoNanoseconds(options_.call_timeout));
    }
    if (!options_.client.token.empty()) {
      ctx->AddMetadata("authorization", "Bearer " + options_.client.token);
    }
    if (!session_id.empty()) ctx->AddMetadata(kSessionHeader, session_id);
    return ctx;
  }

  void BuildRequest(Session* s, Clock::time_point now) {
    const control::Vector6d x = s->world.plant->state();
    absl::StatusOr<control::PoseMeasurement> z = s->world.sensor->Measure(s->t, x.head<3>());
    s->req.Clear();
    s->req.set_session_id(s->id);
    s->req.set_seq(s->seq);
    s->req.set_t_s(s->t);
    if (z.ok() && z->valid) {
      *s->req.mutable_pose() = ToPose(z->pose);
    } else {
      s->req.set_pose_missing(true);
    }
    s->scheduled = paced() ? s->next_due : now;
    s->measured = s->scheduled >= measure_start_ && s->scheduled < end_;
    s->in_flight = true;
  }

  void MaybeSend(Session* s, Clock::time_point now) {
    if (stopping_ || !s->due || s->give_up || s->phase == Session::Phase::kDone) return;
    if (now < s->retry_after) return;  // a wake-up at retry_after is queued
    if (streaming()) {
      if (s->phase == Session::Phase::kNone) {
        s->ctx = NewContext(false, s->id);
        s->stream = s->stub->PrepareAsyncControl(s->ctx.get(), &cq_);
        s->phase = Session::Phase::kStarting;
        s->broken = false;
        s->stream->StartCall(s->tag(Op::kStart));
        ++pending_;
        return;
      }
      if (s->phase != Session::Phase::kReady || s->write_pending || s->read_pending) return;
      if (!s->in_flight) BuildRequest(s, now);
      s->sent = Clock::now();
      s->write_pending = s->read_pending = true;
      pending_ += 2;
      s->stream->Write(s->req, s->tag(Op::kWrite));
      s->stream->Read(&s->reply, s->tag(Op::kRead));
    } else {
      if (s->unary_pending) return;
      if (!s->in_flight) BuildRequest(s, now);
      s->ctx = NewContext(true, s->id);
      s->unary = s->stub->PrepareAsyncStep(s->ctx.get(), s->req, &cq_);
      s->unary_pending = true;
      ++pending_;
      s->sent = Clock::now();
      s->unary->StartCall();
      s->unary->Finish(&s->reply, &s->status, s->tag(Op::kUnary));
    }
    if (paced()) {
      if (s->measured) {
        send_lag_.push_back(
            std::chrono::duration<float, std::micro>(s->sent - s->scheduled).count());
      }
      if (s->sent - s->scheduled > period_) ++late_sends_;
    }
    s->due = false;
  }

  void CompleteStep(Session* s, Clock::time_point now) {
    if (s->measured) {
      const Clock::time_point origin = paced() ? s->scheduled : s->sent;
      latency_.push_back(std::chrono::duration<float, std::micro>(now - origin).count());
      rtt_.push_back(std::chrono::duration<float, std::micro>(now - s->sent).count());
    }
    if (now >= measure_start_ && now <= end_) ++steps_measured_;
    ++steps_total_;
    const double ta = options_.scenario.controller().sample_time_s();
    const control::Vector2d applied = ToVector(s->reply.applied());
    absl::StatusOr<control::Vector2d> held =
        s->world.plant->Advance(applied, ta, static_cast<int>(options_.scenario.rk4_substeps()),
                                *s->world.disturbance, s->t);
    s->in_flight = false;
    s->consecutive_errors = 0;
    if (!held.ok()) {
      Error("PLANT");  // the simulated ship, not the server
      s->give_up = true;
      return;
    }
    s->t += ta;
    ++s->seq;
    if (paced()) {
      s->next_due = s->scheduled + period_;
      if (s->next_due <= now) {
        s->due = true;  // late: send at once (MaybeSend after this event)
      } else {
        Schedule(s, s->next_due);
      }
    } else {
      s->due = true;
    }
  }

  // A failed step (the request stays in flight and is re-sent, same seq).
  void Failed(Session* s, int code, Clock::time_point now) {
    Error(StatusCodeName(code));
    if (++s->consecutive_errors >= kMaxConsecutiveErrors) {
      s->give_up = true;
      return;
    }
    s->retry_after = now + std::chrono::milliseconds(100) * s->consecutive_errors;
    s->due = true;
    Schedule(s, s->retry_after);
  }

  void BeginClose(Session* s) {
    if (streaming()) {
      if (s->phase == Session::Phase::kNone) {
        s->phase = Session::Phase::kDone;
      } else if (s->phase == Session::Phase::kReady && !s->write_pending && !s->read_pending &&
                 !s->broken) {
        s->phase = Session::Phase::kFinishing;
        ++pending_;
        s->stream->WritesDone(s->tag(Op::kWritesDone));
      }
      // kStarting: the Start handler closes; a pending step: its handler does.
    } else if (!s->unary_pending) {
      s->phase = Session::Phase::kDone;
    }
  }

  void FinishIfIdle(Session* s) {
    if (s->broken && !s->write_pending && !s->read_pending &&
        s->phase != Session::Phase::kFinishing) {
      s->phase = Session::Phase::kFinishing;
      ++pending_;
      s->stream->Finish(&s->status, s->tag(Op::kFinish));
    }
  }

  void Handle(Session::Tag* tag, bool ok) {
    Session* s = tag->session;
    const Clock::time_point now = Clock::now();
    switch (tag->op) {
      case Op::kStart:
        if (ok) {
          s->phase = Session::Phase::kReady;
          ++streams_opened_;
          if (stopping_) {
            BeginClose(s);
          } else {
            MaybeSend(s, now);
          }
        } else {
          s->broken = true;
          s->phase = Session::Phase::kReady;  // so that FinishIfIdle finishes it
          FinishIfIdle(s);
        }
        return;
      case Op::kWrite:
        s->write_pending = false;
        if (!ok) s->broken = true;
        break;
      case Op::kRead:
        s->read_pending = false;
        if (ok) {
          CompleteStep(s, now);
        } else {
          s->broken = true;
        }
        break;
      case Op::kWritesDone:
        ++pending_;
        s->stream->Finish(&s->status, s->tag(Op::kFinish));
        return;
      case Op::kFinish: {
        const bool normal_close = !s->broken && !s->in_flight;
        if (!normal_close || !s->status.ok()) {
          if (s->cancelled && s->in_flight) {
            Error("DEADLINE_EXCEEDED");  // no reply within the end-of-run grace
          } else if (s->in_flight || !s->status.ok()) {
            // A stream that ended OK with a step in flight lost that step.
            Failed(s, s->status.ok() ? grpc::StatusCode::UNKNOWN : s->status.error_code(), now);
          }
        }
        s->stream.reset();
        s->ctx.reset();
        s->phase = stopping_ ? Session::Phase::kDone : Session::Phase::kNone;
        s->broken = false;
        if (!stopping_) MaybeSend(s, now);
        return;
      }
      case Op::kUnary:
        s->unary_pending = false;
        if (ok && s->status.ok()) {
          CompleteStep(s, now);
        } else if (s->cancelled) {
          Error("DEADLINE_EXCEEDED");
        } else {
          Failed(s, ok ? s->status.error_code() : grpc::StatusCode::UNKNOWN, now);
        }
        if (stopping_) {
          s->phase = Session::Phase::kDone;
        } else {
          MaybeSend(s, now);
        }
        return;
    }
    // After a write or read completion on a stream.
    if (s->broken) {
      FinishIfIdle(s);
    } else if (stopping_) {
      if (!s->write_pending && !s->read_pending) BeginClose(s);
    } else {
      MaybeSend(s, now);
    }
  }

  const LoadOptions& options_;
  std::vector<Session*> sessions_;
  grpc::CompletionQueue cq_;
  std::mutex mu_;
  std::condition_variable cv_;
  std::priority_queue<Entry, std::vector<Entry>, Later> heap_;
  Clock::time_point start_, measure_start_, end_, stop_deadline_;
  Clock::time_point timer_wake_ = Clock::time_point::max();
  Clock::duration period_{};
  int64_t pending_ = 0;
  bool stopping_ = false;
  bool shutdown_ = false;
};

LoadDriver::LoadDriver(LoadOptions options) : options_(std::move(options)) {
  if (options_.threads < 1) options_.threads = 1;
  if (options_.channels < 1) options_.channels = options_.threads;
}

LoadDriver::~LoadDriver() = default;

void LoadDriver::CountError(const std::string& code, int64_t n) { result_.errors[code] += n; }

absl::Status LoadDriver::Connect() {
  for (int c = 0; c < options_.channels; ++c) {
    ClientOptions co = options_.client;
    co.target = options_.target;
    co.call_timeout = options_.call_timeout;
    absl::StatusOr<std::unique_ptr<ShipControlClient>> client = ShipControlClient::Connect(co);
    if (!client.ok()) return client.status();
    stubs_.push_back(v1::ShipControl::NewStub((*client)->channel()));
    clients_.push_back(*std::move(client));
  }
  return clients_.front()->WaitForConnected(absl::Seconds(10));
}

absl::Status LoadDriver::CreateSessions() {
  const int n = options_.sessions;
  std::vector<std::unique_ptr<Session>> created(n);
  std::vector<std::map<std::string, int64_t>> errors(options_.threads);
  std::vector<std::thread> threads;
  for (int w = 0; w < options_.threads; ++w) {
    threads.emplace_back([this, w, n, &created, &errors] {
      v1::CreateSessionRequest req;
      *req.mutable_config() = options_.scenario.controller();
      *req.mutable_path() = options_.scenario.path();
      *req.mutable_initial_pose() = options_.scenario.initial_pose();
      req.set_start_time_s(0);
      req.set_label("ship_load");
      for (int i = w; i < n; i += options_.threads) {
        const int c = i % options_.channels;
        absl::StatusOr<sim::World> world = sim::BuildWorld(options_.scenario);
        if (!world.ok()) {
          ++errors[w]["WORLD"];
          continue;
        }
        absl::StatusOr<v1::CreateSessionResponse> r = clients_[c]->CreateSession(req);
        if (!r.ok()) {
          ++errors[w][StatusCodeName(static_cast<int>(r.status().code()))];
          continue;
        }
        auto s = std::make_unique<Session>();
        s->index = i;
        s->id = r->session_id();
        s->world = *std::move(world);
        s->stub = stubs_[c].get();
        created[i] = std::move(s);
      }
    });
  }
  for (std::thread& t : threads) t.join();
  for (auto& m : errors) {
    for (auto& [code, count] : m) CountError(code, count);
  }
  for (auto& s : created) {
    if (s != nullptr) sessions_.push_back(std::move(s));
  }
  result_.sessions_created = static_cast<int>(sessions_.size());
  if (sessions_.empty()) return absl::UnavailableError("no session could be created");
  return absl::OkStatus();
}

void LoadDriver::Run() {
  const Clock::time_point start = Clock::now();
  if (options_.idle) {
    std::this_thread::sleep_until(start + Seconds(options_.duration_s));
    return;
  }
  std::vector<std::vector<Session*>> shares(options_.threads);
  for (auto& s : sessions_) shares[s->index % options_.threads].push_back(s.get());
  std::vector<std::unique_ptr<Worker>> workers;
  for (int w = 0; w < options_.threads; ++w) {
    workers.push_back(std::make_unique<Worker>(options_, shares[w], start));
  }
  std::vector<std::thread> threads;
  for (auto& w : workers) threads.emplace_back([&w] { w->Run(); });
  for (std::thread& t : threads) t.join();
  const double measured = std::max(0.0, options_.duration_s - options_.warmup_s);
  result_.measured_s = measured;
  for (auto& w : workers) {
    result_.latency_us.insert(result_.latency_us.end(), w->latency_.begin(), w->latency_.end());
    result_.rtt_us.insert(result_.rtt_us.end(), w->rtt_.begin(), w->rtt_.end());
    result_.send_lag_us.insert(result_.send_lag_us.end(), w->send_lag_.begin(), w->send_lag_.end());
    for (auto& [code, count] : w->errors_) CountError(code, count);
    result_.steps_measured += w->steps_measured_;
    result_.steps_total += w->steps_total_;
    result_.streams_opened += w->streams_opened_;
    result_.late_sends += w->late_sends_;
  }
}

void LoadDriver::CloseSessions() {
  std::vector<std::map<std::string, int64_t>> errors(options_.threads);
  std::vector<std::thread> threads;
  for (int w = 0; w < options_.threads; ++w) {
    threads.emplace_back([this, w, &errors] {
      for (size_t i = w; i < sessions_.size(); i += options_.threads) {
        const Session& s = *sessions_[i];
        absl::Status st = clients_[s.index % options_.channels]->CloseSession(s.id);
        if (!st.ok()) ++errors[w][StatusCodeName(static_cast<int>(st.code()))];
      }
    });
  }
  for (std::thread& t : threads) t.join();
  for (auto& m : errors) {
    for (auto& [code, count] : m) CountError(code, count);
  }
}

}  // namespace shipctl::bench
