// Pose sensor: noise statistics, biases, dropouts, compass wrapping, seeding.
#include "sim/sensors.h"

#include <cmath>
#include <numbers>
#include <vector>

#include <gtest/gtest.h>

#include "control/angles.h"

namespace shipctl::sim {
namespace {

constexpr int kN = 20000;
constexpr double kDeg = std::numbers::pi / 180;

struct Moments {
  double mean = 0, std = 0;
};
Moments Of(const std::vector<double>& x) {
  Moments m;
  for (double v : x) m.mean += v;
  m.mean /= x.size();
  for (double v : x) m.std += (v - m.mean) * (v - m.mean);
  m.std = std::sqrt(m.std / (x.size() - 1));
  return m;
}

// Errors (measured - true) of kN samples at 1 s intervals along a moving pose.
struct Errors {
  std::vector<double> x, y, psi;
  int dropped = 0;
};
Errors Collect(const PoseSensorParams& params, uint64_t seed) {
  auto sensor = PoseSensor::Create(params, seed);
  EXPECT_TRUE(sensor.ok()) << sensor.status();
  Errors e;
  for (int k = 0; k < kN; ++k) {
    const Vector3d truth(3.0 * k, -1.0 * k, 0.001 * k);  // heading winds through many turns
    auto z = sensor->Measure(1.0 * k, truth);
    EXPECT_TRUE(z.ok()) << z.status();
    EXPECT_EQ(z->t, 1.0 * k);
    if (!z->valid) {
      ++e.dropped;
      continue;
    }
    e.x.push_back(z->pose[0] - truth[0]);
    e.y.push_back(z->pose[1] - truth[1]);
    e.psi.push_back(control::WrapToPi(z->pose[2] - truth[2]));
  }
  return e;
}

TEST(PoseSensorTest, WhiteNoiseMeanAndStdMatchSettings) {
  PoseSensorParams p;
  p.gnss_sigma_m = 1.5;
  p.compass_sigma_deg = 0.5;
  const Errors e = Collect(p, 1);
  ASSERT_EQ(e.dropped, 0);
  // 5-sigma bounds of the sample mean (sigma/sqrt(N)) and std (sigma/sqrt(2N)).
  for (const auto* axis : {&e.x, &e.y}) {
    const Moments m = Of(*axis);
    EXPECT_NEAR(m.mean, 0, 5 * 1.5 / std::sqrt(kN));
    EXPECT_NEAR(m.std, 1.5, 5 * 1.5 / std::sqrt(2.0 * kN));
  }
  const Moments h = Of(e.psi);
  EXPECT_NEAR(h.mean, 0, 5 * 0.5 * kDeg / std::sqrt(kN));
  EXPECT_NEAR(h.std, 0.5 * kDeg, 5 * 0.5 * kDeg / std::sqrt(2.0 * kN));
  // x and y noise are independent.
  double cross = 0;
  for (size_t i = 0; i < e.x.size(); ++i) cross += e.x[i] * e.y[i];
  EXPECT_NEAR(cross / e.x.size() / (1.5 * 1.5), 0, 5 / std::sqrt(kN));
}

TEST(PoseSensorTest, NoiselessSensorIsExactUpToWrapping) {
  auto sensor = *PoseSensor::Create(PoseSensorParams(), 0);
  const Vector3d truth(10, 20, 7.0);  // unwrapped heading
  auto z = sensor.Measure(0.0, truth);
  ASSERT_TRUE(z.ok());
  EXPECT_TRUE(z->valid);
  EXPECT_EQ(z->pose[0], 10);
  EXPECT_EQ(z->pose[1], 20);
  EXPECT_NEAR(z->pose[2], 7.0 - 2 * std::numbers::pi, 1e-12);
}

TEST(PoseSensorTest, HeadingIsWrappedToMinusPiPi) {
  PoseSensorParams p;
  p.compass_sigma_deg = 5;
  auto sensor = *PoseSensor::Create(p, 3);
  for (int k = 0; k < 2000; ++k) {
    auto z = sensor.Measure(k, Vector3d(0, 0, -20.0 + 0.02 * k));
    ASSERT_TRUE(z.ok());
    EXPECT_GE(z->pose[2], -std::numbers::pi);
    EXPECT_LT(z->pose[2], std::numbers::pi);
  }
}

TEST(PoseSensorTest, DropoutRateMatchesProbability) {
  PoseSensorParams p;
  p.gnss_sigma_m = 1;
  p.dropout_probability = 0.2;
  const Errors e = Collect(p, 2);
  const double rate = static_cast<double>(e.dropped) / kN;
  EXPECT_NEAR(rate, 0.2, 5 * std::sqrt(0.2 * 0.8 / kN));
  // The remaining samples keep their statistics.
  EXPECT_NEAR(Of(e.x).std, 1.0, 5 / std::sqrt(2.0 * e.x.size()));

  p.dropout_probability = 1.0;
  EXPECT_EQ(Collect(p, 2).dropped, kN);
}

TEST(PoseSensorTest, DroppedSampleIsReportedMissing) {
  PoseSensorParams p;
  p.dropout_probability = 1.0;
  auto sensor = *PoseSensor::Create(p, 0);
  auto z = sensor.Measure(1.0, Vector3d(5, 5, 1));
  ASSERT_TRUE(z.ok());
  EXPECT_FALSE(z->valid);
  EXPECT_EQ(z->t, 1.0);
}

// With a Gauss-Markov bias (tau = sample interval) and no white noise, the
// error is the bias: stationary std sigma and lag-1 correlation e^-1.
TEST(PoseSensorTest, GaussMarkovBiasStationaryStd) {
  PoseSensorParams p;
  p.gnss_bias_sigma_m = 2.0;
  p.gnss_bias_time_constant_s = 1.0;
  p.compass_bias_sigma_deg = 1.0;
  p.compass_bias_time_constant_s = 1.0;
  const Errors e = Collect(p, 4);
  const double rho = std::exp(-1.0);
  const double n_eff = kN * (1 - rho) / (1 + rho);
  EXPECT_NEAR(Of(e.x).std, 2.0, 5 * 2.0 / std::sqrt(2 * n_eff));
  EXPECT_NEAR(Of(e.y).std, 2.0, 5 * 2.0 / std::sqrt(2 * n_eff));
  EXPECT_NEAR(Of(e.psi).std, 1.0 * kDeg, 5 * kDeg / std::sqrt(2 * n_eff));
  double cov = 0, var = 0;
  for (size_t i = 1; i < e.x.size(); ++i) {
    cov += e.x[i] * e.x[i - 1];
    var += e.x[i] * e.x[i];
  }
  EXPECT_NEAR(cov / var, rho, 5 * (1 - rho * rho) / std::sqrt(kN));
}

TEST(PoseSensorTest, ZeroBiasTimeConstantGivesConstantBias) {
  PoseSensorParams p;
  p.gnss_bias_sigma_m = 3.0;
  auto sensor = *PoseSensor::Create(p, 8);
  const Vector3d b = sensor.bias();
  EXPECT_NE(b[0], 0);
  for (int k = 0; k < 10; ++k) {
    auto z = sensor.Measure(k, Vector3d::Zero());
    ASSERT_TRUE(z.ok());
    EXPECT_EQ(z->pose[0], b[0]);
    EXPECT_EQ(z->pose[1], b[1]);
  }
}

TEST(PoseSensorTest, DeterministicPerSeed) {
  PoseSensorParams p;
  p.gnss_sigma_m = 1;
  p.compass_sigma_deg = 1;
  p.gnss_bias_sigma_m = 0.5;
  p.gnss_bias_time_constant_s = 60;
  p.dropout_probability = 0.1;
  auto a = *PoseSensor::Create(p, 99), b = *PoseSensor::Create(p, 99),
       c = *PoseSensor::Create(p, 100);
  bool any_difference = false;
  for (int k = 0; k < 500; ++k) {
    const Vector3d truth(k, 2 * k, 0.01 * k);
    auto za = *a.Measure(0.1 * k, truth), zb = *b.Measure(0.1 * k, truth),
         zc = *c.Measure(0.1 * k, truth);
    ASSERT_EQ(za.valid, zb.valid);
    ASSERT_EQ(za.pose, zb.pose);
    any_difference |= za.valid != zc.valid || za.pose != zc.pose;
  }
  EXPECT_TRUE(any_difference);
}

// Dropouts must not shift the noise stream: the same seed with and without
// dropouts gives the same noise on the samples that arrive.
TEST(PoseSensorTest, DropoutsDoNotShiftTheNoise) {
  PoseSensorParams p;
  p.gnss_sigma_m = 1;
  auto clean = *PoseSensor::Create(p, 5);
  p.dropout_probability = 0.5;
  auto lossy = *PoseSensor::Create(p, 5);
  int arrived = 0;
  for (int k = 0; k < 200; ++k) {
    auto zc = *clean.Measure(k, Vector3d::Zero());
    auto zl = *lossy.Measure(k, Vector3d::Zero());
    if (!zl.valid) continue;
    ++arrived;
    EXPECT_EQ(zl.pose, zc.pose);
  }
  EXPECT_GT(arrived, 50);
}

TEST(PoseSensorTest, RejectsBadParametersAndTimes) {
  PoseSensorParams p;
  p.gnss_sigma_m = -1;
  EXPECT_EQ(PoseSensor::Create(p, 0).status().code(), absl::StatusCode::kInvalidArgument);
  p = PoseSensorParams();
  p.dropout_probability = 1.5;
  EXPECT_EQ(PoseSensor::Create(p, 0).status().code(), absl::StatusCode::kInvalidArgument);
  p = PoseSensorParams();
  p.compass_sigma_deg = NAN;
  EXPECT_EQ(PoseSensor::Create(p, 0).status().code(), absl::StatusCode::kInvalidArgument);

  // Sigmas above 1e6 (m, deg) would let a finite pose measure as infinite.
  p = PoseSensorParams();
  p.gnss_sigma_m = 1e6;
  EXPECT_TRUE(PoseSensor::Create(p, 0).ok());
  for (double PoseSensorParams::*field :
       {&PoseSensorParams::gnss_sigma_m, &PoseSensorParams::compass_sigma_deg,
        &PoseSensorParams::gnss_bias_sigma_m, &PoseSensorParams::compass_bias_sigma_deg}) {
    p = PoseSensorParams();
    p.*field = 1.7e308;
    EXPECT_EQ(PoseSensor::Create(p, 0).status().code(), absl::StatusCode::kInvalidArgument);
    p.*field = 1.5e6;
    EXPECT_EQ(PoseSensor::Create(p, 0).status().code(), absl::StatusCode::kInvalidArgument);
  }

  auto sensor = *PoseSensor::Create(PoseSensorParams(), 0);
  ASSERT_TRUE(sensor.Measure(1.0, Vector3d::Zero()).ok());
  EXPECT_EQ(sensor.Measure(1.0, Vector3d::Zero()).status().code(),
            absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(sensor.Measure(0.5, Vector3d::Zero()).status().code(),
            absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(sensor.Measure(2.0, Vector3d(NAN, 0, 0)).status().code(),
            absl::StatusCode::kInvalidArgument);
  EXPECT_TRUE(sensor.Measure(2.0, Vector3d::Zero()).ok());
}

}  // namespace
}  // namespace shipctl::sim
