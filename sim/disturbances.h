// The simulated environment's disturbances: the paper's
// d1, d2 (docs/design.md, "Model"), an ocean current, a wave-drift bias and constant
// forces, composable and seeded.
//
// A source gives the input-channel disturbance d(t) (N, N m; it enters as
// F (tau + d)) and the earth-fixed current V_c(t) (north, east, m/s; it adds
// to eta_dot). Stochastic parts are Gauss-Markov processes stepped on a fixed
// time grid k * sample_dt (the control rate) and linearly interpolated in
// between, so they can be evaluated at RK4 stage times inside a sample and
// their values depend only on the seed and the grid, not on how often
// AdvanceTo is called.
#ifndef SHIPCTL_SIM_DISTURBANCES_H_
#define SHIPCTL_SIM_DISTURBANCES_H_

#include <cstdint>
#include <memory>
#include <random>
#include <vector>

#include "absl/status/statusor.h"

#include "control/types.h"

namespace shipctl::sim {

using control::Vector2d;

// The seed of component `index` of a scenario with seed `scenario_seed`
// (splitmix64 of both), so that every component has its own stream.
uint64_t DeriveSeed(uint64_t scenario_seed, uint64_t index);

// Seeded normal and uniform variates. mt19937_64's output is fixed by the
// standard and the transforms are our own, so streams are reproducible
// across standard libraries.
class Rng {
 public:
  explicit Rng(uint64_t seed) : engine_(seed) {}
  double Uniform();  // [0, 1)
  double Normal();   // N(0, 1), Box-Muller

 private:
  std::mt19937_64 engine_;
  double spare_ = 0.0;
  bool has_spare_ = false;
};

// A scalar first-order Gauss-Markov process x_dot = -x / tau + w with
// stationary standard deviation sigma, discretised exactly:
//   x_{k+1} = e^{-dt/tau} x_k + sigma sqrt(1 - e^{-2 dt/tau}) w_k.
// Starts from its stationary distribution. tau = +inf gives a random
// constant (drawn once); sigma = 0 gives 0.
class GaussMarkov {
 public:
  GaussMarkov(double tau_s, double sigma, uint64_t seed);
  double value() const { return x_; }
  double Step(double dt);  // advances by dt >= 0, returns the new value

 private:
  double tau_s_, sigma_;
  Rng rng_;
  double x_ = 0.0;
};

// Interface of everything that disturbs the plant.
class DisturbanceSource {
 public:
  virtual ~DisturbanceSource() = default;
  // Input-channel disturbance d(t) (N, N m), t within the advanced range.
  virtual Vector2d Force(double t) const = 0;
  // Earth-fixed current V_c(t) (north, east), m/s.
  virtual Vector2d Current(double t) const = 0;
  // Makes the source evaluable up to time t (generates the stochastic grid
  // points up to the first one at or after t). Idempotent and monotone:
  // calling with an earlier t does nothing. Plant::Advance calls it.
  virtual void AdvanceTo(double t) = 0;
};

// No disturbance at all.
class ZeroDisturbance : public DisturbanceSource {
 public:
  Vector2d Force(double) const override { return Vector2d::Zero(); }
  Vector2d Current(double) const override { return Vector2d::Zero(); }
  void AdvanceTo(double) override {}
};

// The paper's section 4 signals, in units of 1e5 (docs/design.md, "Model"):
// d1 = scale (0.05 sin(0.1 t) - 0.01) 1e5 N, d2 = scale (0.2 sin(0.2 t) + 0.4 cos(0.3 t)) 1e5 N m.
class PaperDisturbance : public DisturbanceSource {
 public:
  explicit PaperDisturbance(double scale = 1.0) : scale_(scale) {}
  static absl::StatusOr<std::unique_ptr<PaperDisturbance>> Create(double scale);  // finite
  Vector2d Force(double t) const override;
  Vector2d Current(double) const override { return Vector2d::Zero(); }
  void AdvanceTo(double) override {}

 private:
  double scale_;
};

// A constant input-channel force.
class ConstantForce : public DisturbanceSource {
 public:
  explicit ConstantForce(const Vector2d& force) : force_(force) {}
  static absl::StatusOr<std::unique_ptr<ConstantForce>> Create(const Vector2d& force);  // finite
  Vector2d Force(double) const override { return force_; }
  Vector2d Current(double) const override { return Vector2d::Zero(); }
  void AdvanceTo(double) override {}

 private:
  Vector2d force_;
};

// Gauss-Markov processes on the grid k * sample_dt, k >= 0, holding the two
// newest grid values and interpolating linearly between them. Shared by the
// stochastic sources; `channels` independent processes.
class GridGaussMarkov {
 public:
  // Seeds channel c with DeriveSeed(seed, c).
  GridGaussMarkov(const std::vector<double>& tau_s, const std::vector<double>& sigma,
                  double sample_dt, uint64_t seed);
  void AdvanceTo(double t);
  // Channel c at time t: linear between the two newest grid points, held
  // outside them.
  double Value(int c, double t) const;

 private:
  double sample_dt_;
  int64_t k_ = 0;  // index of the newest grid point
  std::vector<GaussMarkov> processes_;
  std::vector<double> previous_, newest_;
};

// Earth-fixed current, relative-velocity formulation (scenario.proto
// OceanCurrent): speed = speed_mps + GM(speed_time_constant_s,
// speed_sigma_mps), direction (towards, NED) = direction_rad +
// GM(direction_time_constant_s, direction_sigma_rad); a time constant of 0
// keeps that part constant. V_c = speed (cos dir, sin dir).
struct OceanCurrentParams {
  double speed_mps = 0.0;
  double direction_rad = 0.0;
  double speed_time_constant_s = 0.0;
  double speed_sigma_mps = 0.0;
  double direction_time_constant_s = 0.0;
  double direction_sigma_rad = 0.0;
};

class OceanCurrent : public DisturbanceSource {
 public:
  // InvalidArgument unless all finite, time constants and sigmas >= 0 and
  // sample_dt > 0.
  static absl::StatusOr<std::unique_ptr<OceanCurrent>> Create(const OceanCurrentParams& params,
                                                              double sample_dt, uint64_t seed);
  Vector2d Force(double) const override { return Vector2d::Zero(); }
  Vector2d Current(double t) const override;
  void AdvanceTo(double t) override { variation_.AdvanceTo(t); }

 private:
  OceanCurrent(const OceanCurrentParams& p, double sample_dt, uint64_t seed);
  OceanCurrentParams params_;
  GridGaussMarkov variation_;  // channel 0: speed, 1: direction
};

// Slowly varying wave-drift force: an independent first-order Gauss-Markov
// bias per input channel with time constant time_constant_s and stationary
// std sigma (N, N m).
struct WaveDriftParams {
  double time_constant_s = 0.0;
  Vector2d sigma = Vector2d::Zero();
};

class WaveDrift : public DisturbanceSource {
 public:
  // InvalidArgument unless finite, sigma >= 0, sample_dt > 0, and
  // time_constant_s > 0 (when any sigma > 0).
  static absl::StatusOr<std::unique_ptr<WaveDrift>> Create(const WaveDriftParams& params,
                                                           double sample_dt, uint64_t seed);
  Vector2d Force(double t) const override;
  Vector2d Current(double) const override { return Vector2d::Zero(); }
  void AdvanceTo(double t) override { bias_.AdvanceTo(t); }

 private:
  WaveDrift(const WaveDriftParams& p, double sample_dt, uint64_t seed);
  GridGaussMarkov bias_;
};

// The sum of its children (none: zero).
class CompositeDisturbance : public DisturbanceSource {
 public:
  CompositeDisturbance() = default;
  void Add(std::unique_ptr<DisturbanceSource> child) { children_.push_back(std::move(child)); }
  int size() const { return static_cast<int>(children_.size()); }
  Vector2d Force(double t) const override;
  Vector2d Current(double t) const override;
  void AdvanceTo(double t) override;

 private:
  std::vector<std::unique_ptr<DisturbanceSource>> children_;
};

}  // namespace shipctl::sim

#endif  // SHIPCTL_SIM_DISTURBANCES_H_
