// ship_bench: Google Benchmark suite over the control library.
//
// Every controller-level benchmark replays a closed loop of the paper
// scenario (sim/scenarios/paper.textproto, or $SHIPCTL_SCENARIO) recorded once
// per variant with the very controller being timed (bench/closed_loop.h): the
// plant, disturbances and sensor run outside the timed region, and each
// iteration is one realistic control cycle. The replay starts at
// t = metrics_start_s (100 s; the first 200 steps after a (re)start are
// replayed with the timer paused), so the figures are those of the tracking
// regime, not of the initial transient. Names carry mode and N:
//
//   BM_ControllerStep/{ltv,paper}/N          Nc = min(scenario Nc (5), N)
//   BM_ControllerStepFullNc/{ltv,paper}/N    Nc = N
//   BM_SessionStep/ltv/20                    Session::Step (proto in/out, no gRPC)
//   BM_PredictionBuild/{ltv,paper}/N         linearise + condense only
//   BM_QpSolve/{cold,hot}/20[/start|/nc1]    200 QPs recorded from the closed loop
//   BM_GaSolve/20[/start|/nc1]               the paper's GA on the same QPs
//   BM_EkfUpdate, BM_DirectObserverUpdate
//   BM_Step{Request,Reply}{Serialize,Parse}
//   BM_PacedSocketPingPong/{0,100}           the OS floor of a (paced) round trip
//
// Counters: p50_us / p99_us are per-iteration percentiles (two steady_clock
// reads per iteration, see BM_SteadyClockNow for their cost); GA counters give
// the cost gap to the exact optimum.
#include <sys/socket.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <limits>
#include <map>
#include <memory>
#include <string>
#include <thread>
#include <vector>

#include "absl/strings/str_cat.h"
#include <benchmark/benchmark.h>

#include "bench/closed_loop.h"
#include "common/command_line.h"
#include "common/version.h"
#include "control/direct_observer.h"
#include "control/ekf_observer.h"
#include "control/ga_solver.h"
#include "control/mpc_controller.h"
#include "control/prediction.h"
#include "control/qp_solver.h"
#include "config/config_convert.h"
#include "session/session.h"
#include "shipctl/v1/control_service.pb.h"

namespace shipctl::bench {
namespace {

using Clock = std::chrono::steady_clock;
using control::Vector2d;
using control::Vector3d;

constexpr int kHorizons[] = {5, 10, 20, 40, 80, 160};
constexpr int kRecordedQps = 200;

// ---------------------------------------------------------------------------
// Shared fixtures, computed once per process on first use (outside timing).

const sim::v1::Scenario* Scenario(std::string* error) {
  static absl::StatusOr<sim::v1::Scenario>* scenario =
      new absl::StatusOr<sim::v1::Scenario>(LoadEffectiveScenario(DefaultScenarioPath()));
  if (!scenario->ok()) {
    *error = std::string(scenario->status().message());
    return nullptr;
  }
  return &**scenario;
}

int ScenarioNc(const sim::v1::Scenario& s) {
  const int nc = static_cast<int>(s.controller().mpc().control_horizon());
  return nc > 0 ? nc : static_cast<int>(s.controller().mpc().horizon());
}

int WarmSteps(const sim::v1::Scenario& s) {
  return static_cast<int>(std::lround(s.metrics_start_s() / s.controller().sample_time_s()));
}

const char* ModeName(v1::LinearizationMode m) {
  return m == v1::LINEARIZATION_MODE_PAPER ? "paper" : "ltv";
}

// Recorded QPs and what the recording saw around them.
struct QpSet {
  std::vector<control::QpProblem> qps;
  std::vector<double> exact_objective;    // cold exact solve of each QP
  std::vector<Eigen::Vector2d> exact_x0;  // its first move (scaled inputs)
  control::QpSolverSettings qp_settings;
  control::GaSolverSettings ga_settings;
  // The GA's quality on these QPs (one pass; the GA is deterministic).
  double gap_rel_mean = 0, gap_rel_max = 0, du0_max_kn = 0;
  int64_t ga_better = 0, ga_infeasible = 0;
};

// Cost gap of the GA's point to the exact optimum, relative to the
// improvement the optimum makes over zero input:
//   gap = (J(x_ga) - J(x*)) / (J(0) - J(x*)),  J = 0.5 x'Px + q'x (J(0) = 0),
// so 0 = exact, 1 = no better than zero input (0 is feasible: the bounds
// contain it). Also the largest difference of the first move u_k (the input
// that gets applied), in kN / kN m.
absl::Status ScoreGa(QpSet& set) {
  control::GaSolver ga(set.ga_settings);
  double gap_sum = 0;
  for (size_t i = 0; i < set.qps.size(); ++i) {
    const control::QpProblem& qp = set.qps[i];
    if (absl::Status st = ga.Solve(qp); !st.ok()) return st;
    if (ga.solution().status != control::QpStatus::kOptimal) ++set.ga_infeasible;
    const double j_ga = qp.Objective(ga.solution().x);
    const double j_qp = set.exact_objective[i];
    const double gap = (j_ga - j_qp) / std::max(-j_qp, 1e-12);
    if (gap < -1e-9) ++set.ga_better;  // the exact QP would be wrong
    gap_sum += gap;
    set.gap_rel_max = std::max(set.gap_rel_max, gap);
    const Eigen::Vector2d du =
        (ga.solution().x.head<2>() - set.exact_x0[i]) * (control::kInputScale / 1e3);
    set.du0_max_kn = std::max(set.du0_max_kn, du.cwiseAbs().maxCoeff());
  }
  set.gap_rel_mean = gap_sum / static_cast<double>(set.qps.size());
  return absl::OkStatus();
}

struct Fixture {
  Recording recording;
  std::map<std::string, QpSet> qp_sets;  // by window name
};

// key: mode/N/Nc. Records the closed loop with that controller; for ltv at
// N = 20 also keeps kRecordedQps QPs of two windows: "steady" = t in
// [100, 200) s (tracking) and "start" = t in [0, 100) s (initial transient,
// bounds active).
const Fixture* GetFixture(v1::LinearizationMode mode, int n, int nc, std::string* error) {
  static auto* cache = new std::map<std::string, absl::StatusOr<Fixture>>();
  const std::string key = absl::StrCat(ModeName(mode), "/", n, "/", nc);
  auto it = cache->find(key);
  if (it == cache->end()) {
    const sim::v1::Scenario* s = Scenario(error);
    if (s == nullptr) return nullptr;
    absl::StatusOr<Fixture> fixture = [&]() -> absl::StatusOr<Fixture> {
      absl::StatusOr<v1::ControllerConfig> config = ControllerVariant(*s, mode, n, nc);
      if (!config.ok()) return config.status();
      Fixture f;
      std::map<std::string, int> windows;
      if (mode == v1::LINEARIZATION_MODE_LTV && n == 20) {
        windows = {{"steady", WarmSteps(*s)}, {"start", 0}};
      }
      control::QpSolverSettings qs;
      control::GaSolverSettings gs;
      StepHook hook = [&](int k, const control::MpcController* mpc) {
        if (mpc == nullptr) return;
        qs = mpc->config().qp;
        gs = mpc->config().ga;
        for (const auto& [name, first] : windows) {
          if (k >= first && k < first + kRecordedQps) f.qp_sets[name].qps.push_back(mpc->last_qp());
        }
      };
      absl::StatusOr<Recording> rec = RecordClosedLoop(*s, *config, 0.0, hook);
      if (!rec.ok()) return rec.status();
      f.recording = *std::move(rec);
      for (auto& [name, set] : f.qp_sets) {
        set.qp_settings = qs;
        set.ga_settings = gs;
        control::QpSolver exact(qs);
        exact.set_warm_start(false);
        for (const control::QpProblem& qp : set.qps) {
          if (absl::Status st = exact.Solve(qp); !st.ok()) return st;
          if (exact.solution().status != control::QpStatus::kOptimal) {
            return absl::InternalError("recorded QP not solved to optimality");
          }
          set.exact_objective.push_back(exact.solution().objective);
          set.exact_x0.push_back(exact.solution().x.head<2>());
        }
        if (absl::Status st = ScoreGa(set); !st.ok()) return st;
      }
      return f;
    }();
    it = cache->emplace(key, std::move(fixture)).first;
  }
  if (!it->second.ok()) {
    *error = absl::StrCat(key, ": ", it->second.status().message());
    return nullptr;
  }
  return &*it->second;
}

// Per-iteration wall times, for percentile counters.
class IterationTimes {
 public:
  explicit IterationTimes(const benchmark::State& state) {
    samples_.reserve(
        static_cast<size_t>(std::min<benchmark::IterationCount>(state.max_iterations, 20'000'000)));
  }
  void Add(Clock::time_point a, Clock::time_point b) {
    samples_.push_back(std::chrono::duration<float, std::micro>(b - a).count());
  }
  void Report(benchmark::State& state) {
    if (samples_.empty()) return;
    state.counters["p50_us"] = Percentile(0.50);
    state.counters["p99_us"] = Percentile(0.99);
  }

 private:
  double Percentile(double p) {
    const size_t i = std::min(samples_.size() - 1,
                              static_cast<size_t>(p * static_cast<double>(samples_.size())));
    std::nth_element(samples_.begin(), samples_.begin() + static_cast<std::ptrdiff_t>(i),
                     samples_.end());
    return samples_[i];
  }
  std::vector<float> samples_;
};

// ---------------------------------------------------------------------------
// Controller step.

void BM_ControllerStep(benchmark::State& state, v1::LinearizationMode mode, bool full_nc) {
  std::string error;
  const sim::v1::Scenario* s = Scenario(&error);
  if (s == nullptr) return state.SkipWithError(error.c_str());
  const int n = static_cast<int>(state.range(0));
  const int nc = full_nc ? n : std::min(ScenarioNc(*s), n);
  const Fixture* f = GetFixture(mode, n, nc, &error);
  if (f == nullptr) return state.SkipWithError(error.c_str());
  const std::vector<RecordedStep>& steps = f->recording.steps;
  const size_t warm = static_cast<size_t>(WarmSteps(*s));
  if (steps.size() <= warm) return state.SkipWithError("recording shorter than the warm-up");

  std::unique_ptr<control::Controller> ctl;
  control::StepResult out;
  // A fresh controller replayed up to t = metrics_start_s.
  const auto restart = [&]() -> absl::Status {
    absl::StatusOr<std::unique_ptr<control::Controller>> c =
        BuildScenarioController(*s, f->recording.config);
    if (!c.ok()) return c.status();
    ctl = *std::move(c);
    for (size_t k = 0; k < warm; ++k) {
      if (absl::Status st = ctl->Step(steps[k].input, &out); !st.ok()) return st;
    }
    return absl::OkStatus();
  };
  if (absl::Status st = restart(); !st.ok()) return state.SkipWithError(st.ToString().c_str());

  IterationTimes times(state);
  int64_t mismatches = 0, iterations_qp = 0;
  size_t k = warm;
  for (auto _ : state) {
    if (k == steps.size()) {
      state.PauseTiming();
      if (absl::Status st = restart(); !st.ok()) {
        state.SkipWithError(st.ToString().c_str());
        break;
      }
      k = warm;
      state.ResumeTiming();
    }
    const Clock::time_point t0 = Clock::now();
    absl::Status st = ctl->Step(steps[k].input, &out);
    const Clock::time_point t1 = Clock::now();
    benchmark::DoNotOptimize(st);
    benchmark::DoNotOptimize(out.applied.data());
    times.Add(t0, t1);
    // The replay must be the recorded closed loop, step for step.
    mismatches += (out.applied != steps[k].applied) ? 1 : 0;
    iterations_qp += out.solver_iterations;
    ++k;
  }
  state.SetItemsProcessed(state.iterations());
  times.Report(state);
  state.counters["replay_mismatch"] = static_cast<double>(mismatches);
  state.counters["qp_iter"] =
      benchmark::Counter(static_cast<double>(iterations_qp), benchmark::Counter::kAvgIterations);
}

// Session::Step: the controller step plus proto validation/conversion and the
// reply message, i.e. the server's work per step without gRPC.
void BM_SessionStep(benchmark::State& state, v1::LinearizationMode mode) {
  std::string error;
  const sim::v1::Scenario* s = Scenario(&error);
  if (s == nullptr) return state.SkipWithError(error.c_str());
  const int n = static_cast<int>(state.range(0));
  const Fixture* f = GetFixture(mode, n, std::min(ScenarioNc(*s), n), &error);
  if (f == nullptr) return state.SkipWithError(error.c_str());
  const std::vector<RecordedStep>& steps = f->recording.steps;
  const size_t warm = static_cast<size_t>(WarmSteps(*s));

  v1::CreateSessionRequest create;
  *create.mutable_config() = f->recording.config;
  *create.mutable_path() = s->path();
  *create.mutable_initial_pose() = s->initial_pose();
  std::vector<v1::StepRequest> requests(steps.size());
  for (size_t k = 0; k < steps.size(); ++k) {
    requests[k].set_session_id("0123456789abcdef0123456789abcdef");
    requests[k].set_seq(k);
    requests[k].set_t_s(steps[k].input.t);
    *requests[k].mutable_pose() = ToPose(steps[k].input.pose);
  }
  std::unique_ptr<Session> session;
  const auto restart = [&]() -> absl::Status {
    absl::StatusOr<std::unique_ptr<Session>> c = Session::Create(create);
    if (!c.ok()) return c.status();
    session = *std::move(c);
    for (size_t k = 0; k < warm; ++k) {
      if (absl::StatusOr<v1::StepReply> r = session->Step(requests[k]); !r.ok()) return r.status();
    }
    return absl::OkStatus();
  };
  if (absl::Status st = restart(); !st.ok()) return state.SkipWithError(st.ToString().c_str());
  IterationTimes times(state);
  size_t k = warm;
  for (auto _ : state) {
    if (k == steps.size()) {
      state.PauseTiming();
      if (absl::Status st = restart(); !st.ok()) {
        state.SkipWithError(st.ToString().c_str());
        break;
      }
      k = warm;
      state.ResumeTiming();
    }
    const Clock::time_point t0 = Clock::now();
    absl::StatusOr<v1::StepReply> reply = session->Step(requests[k]);
    const Clock::time_point t1 = Clock::now();
    benchmark::DoNotOptimize(reply);
    times.Add(t0, t1);
    ++k;
  }
  state.SetItemsProcessed(state.iterations());
  times.Report(state);
}

// Linearise and condense (eq. 16-17) only, at the recorded states.
void BM_PredictionBuild(benchmark::State& state, v1::LinearizationMode mode) {
  std::string error;
  const sim::v1::Scenario* s = Scenario(&error);
  if (s == nullptr) return state.SkipWithError(error.c_str());
  const int n = static_cast<int>(state.range(0));
  // The states of the N = 20 closed loop: the prediction's cost does not
  // depend on where they come from.
  const Fixture* f =
      GetFixture(v1::LINEARIZATION_MODE_LTV, 20, std::min(ScenarioNc(*s), 20), &error);
  if (f == nullptr) return state.SkipWithError(error.c_str());
  absl::StatusOr<control::ShipParams> ship = ToShipParams(f->recording.config.ship());
  if (!ship.ok()) return state.SkipWithError(ship.status().ToString().c_str());
  control::PredictionConfig pc;
  pc.ship = *ship;
  pc.sample_time_s = s->controller().sample_time_s();
  pc.horizon = n;
  pc.control_horizon = std::min(ScenarioNc(*s), n);
  pc.mode = mode == v1::LINEARIZATION_MODE_PAPER ? control::LinearizationMode::kPaper
                                                 : control::LinearizationMode::kLtv;
  if (absl::Status st = pc.Validate(); !st.ok()) return state.SkipWithError(st.ToString().c_str());
  control::Predictor predictor(pc);
  const std::vector<RecordedStep>& steps = f->recording.steps;
  const size_t first = static_cast<size_t>(WarmSteps(*s));
  std::vector<Vector2d> u_nominal(n);
  size_t k = first;
  for (auto _ : state) {
    if (k == steps.size()) k = first;
    std::fill(u_nominal.begin(), u_nominal.end(), steps[k].applied);  // N stores: negligible
    predictor.Build(steps[k].truth, u_nominal, Vector2d::Zero(), Vector2d::Zero());
    benchmark::DoNotOptimize(predictor.H().data());
    benchmark::DoNotOptimize(predictor.b().data());
    ++k;
  }
  state.SetItemsProcessed(state.iterations());
}

// ---------------------------------------------------------------------------
// QP and GA on recorded QPs.

const QpSet* GetQpSet(const std::string& window, int nc, std::string* error) {
  const Fixture* f = GetFixture(v1::LINEARIZATION_MODE_LTV, 20, nc, error);
  if (f == nullptr) return nullptr;
  auto it = f->qp_sets.find(window);
  if (it == f->qp_sets.end() || it->second.qps.empty()) {
    *error = "QP window not recorded";
    return nullptr;
  }
  return &it->second;
}

void BM_QpSolve(benchmark::State& state, bool hot, const std::string& window, int nc_override) {
  std::string error;
  const sim::v1::Scenario* s = Scenario(&error);
  if (s == nullptr) return state.SkipWithError(error.c_str());
  const int nc = nc_override > 0 ? nc_override : ScenarioNc(*s);
  const QpSet* set = GetQpSet(window, nc, &error);
  if (set == nullptr) return state.SkipWithError(error.c_str());
  control::QpSolver solver(set->qp_settings);
  solver.set_warm_start(hot);
  IterationTimes times(state);
  int64_t iterations = 0, non_optimal = 0, active = 0;
  double max_rel_err = 0.0;
  size_t i = 0;
  for (auto _ : state) {
    if (i == set->qps.size()) {
      // The sequence restarts: forget the working set of its last QP.
      state.PauseTiming();
      solver.ResetWorkingSet();
      i = 0;
      state.ResumeTiming();
    }
    const Clock::time_point t0 = Clock::now();
    absl::Status st = solver.Solve(set->qps[i]);
    const Clock::time_point t1 = Clock::now();
    benchmark::DoNotOptimize(st);
    benchmark::DoNotOptimize(solver.solution().x.data());
    times.Add(t0, t1);
    const control::QpSolution& sol = solver.solution();
    iterations += sol.iterations;
    non_optimal += sol.status == control::QpStatus::kOptimal ? 0 : 1;
    active += solver.working_set_size();
    const double ref = set->exact_objective[i];
    max_rel_err =
        std::max(max_rel_err, std::abs(sol.objective - ref) / std::max(1.0, std::abs(ref)));
    ++i;
  }
  state.SetItemsProcessed(state.iterations());
  times.Report(state);
  state.counters["iter"] =
      benchmark::Counter(static_cast<double>(iterations), benchmark::Counter::kAvgIterations);
  state.counters["active"] =
      benchmark::Counter(static_cast<double>(active), benchmark::Counter::kAvgIterations);
  state.counters["non_optimal"] = static_cast<double>(non_optimal);
  state.counters["obj_rel_err_max"] = max_rel_err;
  state.counters["n"] = set->qps.front().num_variables();
}

// The GA on the same QPs; quality counters from ScoreGa.
void BM_GaSolve(benchmark::State& state, const std::string& window, int nc_override) {
  std::string error;
  const sim::v1::Scenario* s = Scenario(&error);
  if (s == nullptr) return state.SkipWithError(error.c_str());
  const int nc = nc_override > 0 ? nc_override : ScenarioNc(*s);
  const QpSet* set = GetQpSet(window, nc, &error);
  if (set == nullptr) return state.SkipWithError(error.c_str());
  control::GaSolver ga(set->ga_settings);
  size_t i = 0;
  for (auto _ : state) {
    if (i == set->qps.size()) i = 0;
    absl::Status st = ga.Solve(set->qps[i]);
    benchmark::DoNotOptimize(st);
    benchmark::DoNotOptimize(ga.solution().x.data());
    ++i;
  }
  state.SetItemsProcessed(state.iterations());
  state.counters["gap_rel_mean"] = set->gap_rel_mean;
  state.counters["gap_rel_max"] = set->gap_rel_max;
  state.counters["du0_max_kN"] = set->du0_max_kn;
  state.counters["ga_better"] = static_cast<double>(set->ga_better);
  state.counters["ga_infeasible"] = static_cast<double>(set->ga_infeasible);
  state.counters["n"] = set->qps.front().num_variables();
  state.counters["population"] = set->ga_settings.population;
  state.counters["generations"] = set->ga_settings.generations;
}

// ---------------------------------------------------------------------------
// Observers, fed the recorded poses and applied inputs of the N = 20 loop.

template <typename Observer>
void RunObserver(benchmark::State& state, Observer& observer) {
  std::string error;
  const sim::v1::Scenario* s = Scenario(&error);
  if (s == nullptr) return state.SkipWithError(error.c_str());
  const Fixture* f =
      GetFixture(v1::LINEARIZATION_MODE_LTV, 20, std::min(ScenarioNc(*s), 20), &error);
  if (f == nullptr) return state.SkipWithError(error.c_str());
  const std::vector<RecordedStep>& steps = f->recording.steps;
  observer.Reset(steps[0].input.t, steps[0].input.pose);
  size_t k = 1;
  int64_t failures = 0;
  for (auto _ : state) {
    if (k == steps.size()) {
      state.PauseTiming();
      observer.Reset(steps[0].input.t, steps[0].input.pose);
      k = 1;
      state.ResumeTiming();
    }
    const RecordedStep& st = steps[k];
    const control::PoseMeasurement z{st.input.t, st.input.pose_valid, st.input.pose};
    absl::Status status = observer.Update(z, steps[k - 1].applied);
    benchmark::DoNotOptimize(status);
    benchmark::DoNotOptimize(observer.estimate().state.data());
    failures += status.ok() ? 0 : 1;
    ++k;
  }
  state.SetItemsProcessed(state.iterations());
  state.counters["failures"] = static_cast<double>(failures);
}

void BM_EkfUpdate(benchmark::State& state) {
  control::EkfObserverConfig config;  // Table 1 ship, documented defaults
  control::EkfObserver ekf(config);
  RunObserver(state, ekf);
}

void BM_DirectObserverUpdate(benchmark::State& state) {
  std::string error;
  const sim::v1::Scenario* s = Scenario(&error);
  if (s == nullptr) return state.SkipWithError(error.c_str());
  control::DirectObserverConfig config;
  config.filter_time_constant_s = s->controller().direct_observer().filter_time_constant_s();
  config.sample_time_s = s->controller().sample_time_s();
  control::DirectObserver observer(config);
  RunObserver(state, observer);
}

// ---------------------------------------------------------------------------
// Serialization of the Control stream's messages (realistic contents: the
// recorded poses, and the replies the session gave to them).

struct Messages {
  std::vector<v1::StepRequest> requests;
  std::vector<v1::StepReply> replies;
  std::vector<std::string> request_bytes, reply_bytes;
};

const Messages* GetMessages(std::string* error) {
  static absl::StatusOr<Messages>* cache = nullptr;
  if (cache == nullptr) {
    cache = new absl::StatusOr<Messages>([&]() -> absl::StatusOr<Messages> {
      const sim::v1::Scenario* s = Scenario(error);
      if (s == nullptr) return absl::InternalError(*error);
      const Fixture* f =
          GetFixture(v1::LINEARIZATION_MODE_LTV, 20, std::min(ScenarioNc(*s), 20), error);
      if (f == nullptr) return absl::InternalError(*error);
      v1::CreateSessionRequest create;
      *create.mutable_config() = f->recording.config;
      *create.mutable_path() = s->path();
      *create.mutable_initial_pose() = s->initial_pose();
      absl::StatusOr<std::unique_ptr<Session>> session = Session::Create(create);
      if (!session.ok()) return session.status();
      Messages m;
      const size_t first = static_cast<size_t>(WarmSteps(*s));
      for (size_t k = 0; k < f->recording.steps.size() && k < first + kRecordedQps; ++k) {
        v1::StepRequest req;
        req.set_session_id("0123456789abcdef0123456789abcdef");  // the server's 128-bit hex ids
        req.set_seq(k);
        req.set_t_s(f->recording.steps[k].input.t);
        *req.mutable_pose() = ToPose(f->recording.steps[k].input.pose);
        absl::StatusOr<v1::StepReply> reply = (*session)->Step(req);
        if (!reply.ok()) return reply.status();
        reply->set_session_id(req.session_id());
        if (k < first) continue;
        m.request_bytes.push_back(req.SerializeAsString());
        m.reply_bytes.push_back(reply->SerializeAsString());
        m.requests.push_back(std::move(req));
        m.replies.push_back(*std::move(reply));
      }
      return m;
    }());
  }
  if (!cache->ok()) {
    *error = std::string(cache->status().message());
    return nullptr;
  }
  return &**cache;
}

template <typename Msg>
void Serialize(benchmark::State& state, const std::vector<Msg>& msgs) {
  std::string buf;
  size_t i = 0;
  int64_t bytes = 0;
  for (auto _ : state) {
    if (i == msgs.size()) i = 0;
    msgs[i].SerializeToString(&buf);
    benchmark::DoNotOptimize(buf.data());
    bytes += static_cast<int64_t>(buf.size());
    ++i;
  }
  state.SetItemsProcessed(state.iterations());
  state.SetBytesProcessed(bytes);
  state.counters["bytes"] =
      benchmark::Counter(static_cast<double>(bytes), benchmark::Counter::kAvgIterations);
}

template <typename Msg>
void Parse(benchmark::State& state, const std::vector<std::string>& bytes) {
  Msg msg;
  size_t i = 0;
  int64_t total = 0, failures = 0;
  for (auto _ : state) {
    if (i == bytes.size()) i = 0;
    failures += msg.ParseFromString(bytes[i]) ? 0 : 1;
    benchmark::DoNotOptimize(msg);
    total += static_cast<int64_t>(bytes[i].size());
    ++i;
  }
  state.SetItemsProcessed(state.iterations());
  state.SetBytesProcessed(total);
  state.counters["failures"] = static_cast<double>(failures);
}

void BM_StepRequestSerialize(benchmark::State& state) {
  std::string error;
  const Messages* m = GetMessages(&error);
  if (m == nullptr) return state.SkipWithError(error.c_str());
  Serialize(state, m->requests);
}
void BM_StepRequestParse(benchmark::State& state) {
  std::string error;
  const Messages* m = GetMessages(&error);
  if (m == nullptr) return state.SkipWithError(error.c_str());
  Parse<v1::StepRequest>(state, m->request_bytes);
}
void BM_StepReplySerialize(benchmark::State& state) {
  std::string error;
  const Messages* m = GetMessages(&error);
  if (m == nullptr) return state.SkipWithError(error.c_str());
  Serialize(state, m->replies);
}
void BM_StepReplyParse(benchmark::State& state) {
  std::string error;
  const Messages* m = GetMessages(&error);
  if (m == nullptr) return state.SkipWithError(error.c_str());
  Parse<v1::StepReply>(state, m->reply_bytes);
}

// The cost of one steady_clock read (two per iteration in the p50/p99
// counters of the other benchmarks).
void BM_SteadyClockNow(benchmark::State& state) {
  for (auto _ : state) benchmark::DoNotOptimize(Clock::now());
}

bool ReadByte(int fd, char* c) {
  ssize_t n;
  do {
    n = read(fd, c, 1);
  } while (n < 0 && errno == EINTR);
  return n == 1;
}
bool WriteByte(int fd, char c) {
  ssize_t n;
  do {
    n = write(fd, &c, 1);
  } while (n < 0 && errno == EINTR);
  return n == 1;
}

// The operating system's floor under a paced round trip: two threads ping-pong
// one byte over a unix socketpair (blocking reads, as gRPC's pollers block in
// epoll), the pinging thread sleeping 1/rate between round trips (rate 0: back
// to back). A loopback gRPC step is at least two such wake-ups (server, then
// client), so when the machine's idle wake-up is slow no RPC path can be fast
// at a low rate. Manual time = the round trip only.
void BM_PacedSocketPingPong(benchmark::State& state) {
  const int rate_hz = static_cast<int>(state.range(0));
  int fds[2];
  if (socketpair(AF_UNIX, SOCK_STREAM, 0, fds) != 0) return state.SkipWithError("socketpair");
  // Whichever side fails shuts the pair down, so the other's read returns.
  std::thread echo([fd = fds[1]] {
    char c;
    while (ReadByte(fd, &c) && c != 'q') {
      if (!WriteByte(fd, c)) break;
    }
    shutdown(fd, SHUT_RDWR);
  });
  IterationTimes times(state);
  const auto period =
      rate_hz > 0 ? std::chrono::microseconds(1'000'000 / rate_hz) : std::chrono::microseconds(0);
  auto next = Clock::now();
  bool failed = false;
  for (auto _ : state) {
    if (rate_hz > 0) {
      next += period;
      std::this_thread::sleep_until(next);
    }
    char c = 'p';
    const Clock::time_point a = Clock::now();
    failed = !WriteByte(fds[0], c) || !ReadByte(fds[0], &c);
    const Clock::time_point b = Clock::now();
    if (failed) break;
    times.Add(a, b);
    state.SetIterationTime(std::chrono::duration<double>(b - a).count());
  }
  if (!WriteByte(fds[0], 'q')) shutdown(fds[0], SHUT_RDWR);
  echo.join();
  close(fds[0]);
  close(fds[1]);
  if (failed) return state.SkipWithError("socket ping-pong failed");
  times.Report(state);
}

void RegisterAll() {
  using benchmark::RegisterBenchmark;
  for (v1::LinearizationMode mode : {v1::LINEARIZATION_MODE_LTV, v1::LINEARIZATION_MODE_PAPER}) {
    const std::string m = ModeName(mode);
    for (int n : kHorizons) {
      RegisterBenchmark(("BM_ControllerStep/" + m).c_str(), BM_ControllerStep, mode, false)
          ->Arg(n)
          ->Unit(benchmark::kMicrosecond);
    }
    for (int n : kHorizons) {
      RegisterBenchmark(("BM_ControllerStepFullNc/" + m).c_str(), BM_ControllerStep, mode, true)
          ->Arg(n)
          ->Unit(benchmark::kMicrosecond);
    }
  }
  RegisterBenchmark("BM_SessionStep/ltv", BM_SessionStep, v1::LINEARIZATION_MODE_LTV)
      ->Arg(20)
      ->Unit(benchmark::kMicrosecond);
  for (v1::LinearizationMode mode : {v1::LINEARIZATION_MODE_LTV, v1::LINEARIZATION_MODE_PAPER}) {
    for (int n : kHorizons) {
      RegisterBenchmark(absl::StrCat("BM_PredictionBuild/", ModeName(mode)).c_str(),
                        BM_PredictionBuild, mode)
          ->Arg(n)
          ->Unit(benchmark::kMicrosecond);
    }
  }
  // QPs of the paper scenario's controller (N = 20, Nc = 5) and of Nc = 1
  // (the paper's GA set-up: NVAR = 2).
  struct QpCase {
    const char* suffix;
    const char* window;
    int nc;  // 0: the scenario's
  };
  for (const QpCase& c : {QpCase{"", "steady", 0}, QpCase{"/start", "start", 0},
                          QpCase{"/nc1", "steady", 1}, QpCase{"/nc1/start", "start", 1}}) {
    for (bool hot : {false, true}) {
      RegisterBenchmark(absl::StrCat("BM_QpSolve/", hot ? "hot" : "cold", "/20", c.suffix).c_str(),
                        BM_QpSolve, hot, std::string(c.window), c.nc)
          ->Unit(benchmark::kMicrosecond);
    }
    RegisterBenchmark(absl::StrCat("BM_GaSolve/20", c.suffix).c_str(), BM_GaSolve,
                      std::string(c.window), c.nc)
        ->Unit(benchmark::kMicrosecond);
  }
  RegisterBenchmark("BM_EkfUpdate", BM_EkfUpdate)->Unit(benchmark::kMicrosecond);
  RegisterBenchmark("BM_DirectObserverUpdate", BM_DirectObserverUpdate)
      ->Unit(benchmark::kMicrosecond);
  RegisterBenchmark("BM_StepRequestSerialize", BM_StepRequestSerialize);
  RegisterBenchmark("BM_StepRequestParse", BM_StepRequestParse);
  RegisterBenchmark("BM_StepReplySerialize", BM_StepReplySerialize);
  RegisterBenchmark("BM_StepReplyParse", BM_StepReplyParse);
  RegisterBenchmark("BM_SteadyClockNow", BM_SteadyClockNow);
  // Back to back, and at the 100 Hz of the paced stream round trip (300 round
  // trips: 3 s).
  RegisterBenchmark("BM_PacedSocketPingPong", BM_PacedSocketPingPong)
      ->Arg(0)
      ->UseManualTime()
      ->Unit(benchmark::kMicrosecond);
  RegisterBenchmark("BM_PacedSocketPingPong", BM_PacedSocketPingPong)
      ->Arg(100)
      ->Iterations(300)
      ->UseManualTime()
      ->Unit(benchmark::kMicrosecond);
}

}  // namespace
}  // namespace shipctl::bench

namespace {

// The console reporter, remembering whether a benchmark failed (skipped with
// an error), so that the exit status says so (the CTest smoke run relies on it).
class CheckingReporter : public benchmark::ConsoleReporter {
 public:
  explicit CheckingReporter(OutputOptions options) : ConsoleReporter(options) {}
  void ReportRuns(const std::vector<Run>& runs) override {
    for (const Run& run : runs) failed_ = failed_ || run.error_occurred;
    ConsoleReporter::ReportRuns(runs);
  }
  bool failed() const { return failed_; }

 private:
  bool failed_ = false;
};

}  // namespace

int main(int argc, char** argv) {
  // Colour as the library's own console reporter would choose it: only on a
  // terminal, and never with --benchmark_color=false.
  bool color = isatty(STDOUT_FILENO) != 0;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    if (a == "--benchmark_color=false" || a == "--benchmark_color=no") color = false;
    if (a == "--benchmark_color=true" || a == "--benchmark_color=yes") color = true;
  }
  // Google Benchmark owns the other flags (--help lists them); --version is
  // the one every shipctl binary has.
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    if (a == "--version" || a == "-version") {
      std::printf("%s\n", shipctl::VersionLine("ship_bench").c_str());
      return shipctl::kExitOk;
    }
  }
  shipctl::bench::RegisterAll();
  benchmark::Initialize(&argc, argv);
  // Exit codes: 0 ok, 1 a benchmark failed its check or none matched, 2 bad
  // usage.
  if (benchmark::ReportUnrecognizedArguments(argc, argv)) return shipctl::kExitUsage;
  CheckingReporter reporter(color ? benchmark::ConsoleReporter::OO_ColorTabular
                                  : benchmark::ConsoleReporter::OO_Tabular);
  const size_t ran = benchmark::RunSpecifiedBenchmarks(&reporter);
  benchmark::Shutdown();
  if (ran == 0) {
    std::fprintf(stderr, "ship_bench: no benchmark matched the filter\n");
    return shipctl::kExitFailure;
  }
  return reporter.failed() ? shipctl::kExitFailure : shipctl::kExitOk;
}
