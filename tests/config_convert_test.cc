// Protobuf configuration -> control library: the effective configuration
// (documented defaults, validation, idempotence), conversions, and the
// reference built from a path spec.
#include "config/config_convert.h"

#include <cmath>
#include <limits>
#include <numbers>
#include <string>

#include "control/ekf_observer.h"
#include "control/los_pid_controller.h"
#include "google/protobuf/util/message_differencer.h"
#include "session/session.h"
#include <gtest/gtest.h>

#include "tests/testing/requests.h"

namespace shipctl {
namespace {

using google::protobuf::util::MessageDifferencer;

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
constexpr double kInf = std::numeric_limits<double>::infinity();

v1::ControllerConfig Effective(const v1::ControllerConfig& c) {
  absl::StatusOr<v1::ControllerConfig> e = EffectiveControllerConfig(c);
  EXPECT_TRUE(e.ok()) << e.status();
  return e.ok() ? *e : v1::ControllerConfig();
}

// InvalidArgument with a message that names `field`.
void ExpectRejected(const v1::ControllerConfig& c, const std::string& field) {
  absl::StatusOr<v1::ControllerConfig> e = EffectiveControllerConfig(c);
  ASSERT_FALSE(e.ok()) << "accepted; expected a complaint about " << field;
  EXPECT_EQ(e.status().code(), absl::StatusCode::kInvalidArgument) << e.status();
  EXPECT_NE(e.status().message().find(field), std::string::npos)
      << "message \"" << e.status().message() << "\" does not name " << field;
  EXPECT_EQ(e.status().message().find('\n'), std::string::npos) << "one line";
}

TEST(ConfigConvertTest, EmptyConfigGetsTheDocumentedDefaults) {
  const v1::ControllerConfig e = Effective(v1::ControllerConfig());
  EXPECT_EQ(e.kind(), v1::CONTROLLER_KIND_MPC);
  EXPECT_EQ(e.sample_time_s(), 0.5);
  EXPECT_EQ(e.mpc().horizon(), 20u);
  EXPECT_EQ(e.mpc().control_horizon(), 20u);
  EXPECT_EQ(e.bounds().min().surge_n(), -2e5);
  EXPECT_EQ(e.bounds().max().surge_n(), 2e5);
  EXPECT_EQ(e.bounds().min().yaw_nm(), -3e5);
  EXPECT_EQ(e.bounds().max().yaw_nm(), 3e5);
  EXPECT_EQ(e.mpc().q().x(), 1.0);
  EXPECT_EQ(e.mpc().q().y(), 1.0);
  EXPECT_EQ(e.mpc().q().psi(), 100.0);
  EXPECT_EQ(e.mpc().r().surge(), 0.001);
  EXPECT_EQ(e.mpc().r().yaw(), 0.001);
  EXPECT_EQ(e.mpc().terminal_weight(), 1.0);
  EXPECT_EQ(e.mpc().reference_gain(), 0.0);
  EXPECT_EQ(e.mpc().linearization(), v1::LINEARIZATION_MODE_LTV);
  EXPECT_EQ(e.mpc().solver(), v1::SOLVER_KIND_QP);
  EXPECT_EQ(e.mpc().qp().max_iterations(), 320u);  // 16 Nc, Nc = 20
  EXPECT_EQ(e.mpc().ga().population(), 60u);
  EXPECT_EQ(e.mpc().ga().generations(), 60u);
  EXPECT_EQ(e.mpc().ga().seed(), 1u);
  EXPECT_EQ(e.observer(), v1::OBSERVER_KIND_DIRECT);
  ASSERT_TRUE(e.estimator().has_compensate());
  EXPECT_TRUE(e.estimator().compensate());
  ASSERT_TRUE(e.estimator().has_delay_compensated());
  EXPECT_TRUE(e.estimator().delay_compensated());  // LTV
  EXPECT_TRUE(e.ekf().has_estimate_current());
  // Table 1.
  EXPECT_EQ(e.ship().m11_kg(), 120e3);
  EXPECT_EQ(e.ship().m22_kg(), 177.9e3);
  EXPECT_EQ(e.ship().m33_kgm2(), 636e5);
  EXPECT_EQ(e.ship().d11_kgps(), 215e2);
  EXPECT_EQ(e.ship().d22_kgps(), 177e3);
  EXPECT_EQ(e.ship().d33_kgm2ps(), 802e4);
  // LOS+PID defaults are filled too (docs/configuration.md).
  EXPECT_EQ(e.los_pid().lookahead_m(), 40.0);
}

TEST(ConfigConvertTest, EkfAndLosPidFieldsGetTheLibraryDefaults) {
  const v1::ControllerConfig e = Effective(v1::ControllerConfig());
  const control::EkfObserverConfig ed;
  EXPECT_EQ(e.ekf().disturbance_process_sigma(), ed.disturbance_process_sigma);
  EXPECT_EQ(e.ekf().disturbance_process_sigma(), 2000.0);  // N m per sqrt(s), as documented
  EXPECT_EQ(e.ekf().current_process_sigma(), 0.003);
  EXPECT_EQ(e.ekf().surge_disturbance_process_sigma(), ed.surge_disturbance_process_sigma);
  EXPECT_EQ(e.ekf().initial_velocity_sigma_mps(), ed.initial_velocity_sigma);
  EXPECT_EQ(e.ekf().initial_yaw_rate_sigma_radps(), ed.initial_yaw_rate_sigma);
  EXPECT_EQ(e.ekf().initial_disturbance_sigma(), ed.initial_disturbance_sigma);
  ASSERT_TRUE(e.ekf().has_initial_current_sigma_mps());
  EXPECT_EQ(e.ekf().initial_current_sigma_mps(), ed.initial_current_sigma);
  const control::LosPidConfig ld;
  EXPECT_EQ(e.los_pid().heading_kp(), ld.heading_kp);
  EXPECT_EQ(e.los_pid().heading_ki(), ld.heading_ki);
  EXPECT_EQ(e.los_pid().heading_kd(), ld.heading_kd);
  EXPECT_EQ(e.los_pid().surge_kp(), ld.surge_kp);
  EXPECT_EQ(e.los_pid().surge_ki(), ld.surge_ki);
  EXPECT_EQ(e.los_pid().along_track_gain(), ld.along_track_gain);
  ASSERT_TRUE(e.los_pid().has_max_speed_correction_mps());
  EXPECT_EQ(e.los_pid().max_speed_correction_mps(), ld.max_speed_correction);
  ASSERT_TRUE(e.los_pid().has_feedforward_lead_s());
  EXPECT_EQ(e.los_pid().feedforward_lead_s(), ld.feedforward_lead_s);
  EXPECT_EQ(e.los_pid().cross_track_integral_gain(), ld.cross_track_integral_gain);
  ASSERT_TRUE(e.los_pid().has_compensate_current());
  EXPECT_EQ(e.los_pid().compensate_current(), ld.compensate_current);
}

v1::PathSpec SegmentSpec();  // below

TEST(ConfigConvertTest, EkfAndLosPidFieldsReachTheController) {
  v1::ControllerConfig c;
  c.set_kind(v1::CONTROLLER_KIND_LOS_PID);
  c.set_observer(v1::OBSERVER_KIND_EKF);
  v1::EkfConfig& k = *c.mutable_ekf();
  k.set_surge_disturbance_process_sigma(800);
  k.set_initial_velocity_sigma_mps(0.5);
  k.set_initial_yaw_rate_sigma_radps(0.01);
  k.set_initial_disturbance_sigma(1e4);
  k.set_initial_current_sigma_mps(0);  // explicit 0 is kept: the current starts known
  v1::LosPidConfig& l = *c.mutable_los_pid();
  l.set_max_speed_correction_mps(0);  // explicit 0: no along-track correction
  l.set_feedforward_lead_s(0);        // explicit 0: no lead
  l.set_cross_track_integral_gain(0.02);
  l.set_compensate_current(false);
  const v1::ControllerConfig e = Effective(c);
  EXPECT_EQ(e.ekf().initial_current_sigma_mps(), 0.0);
  EXPECT_EQ(e.los_pid().feedforward_lead_s(), 0.0);
  auto ref = ToReference(SegmentSpec());
  ASSERT_TRUE(ref.ok());
  auto ctl = BuildController(e, *ref);
  ASSERT_TRUE(ctl.ok()) << ctl.status();
  const auto* los = dynamic_cast<const control::LosPidController*>(ctl->get());
  ASSERT_NE(los, nullptr);
  EXPECT_EQ(los->config().max_speed_correction, 0.0);
  EXPECT_EQ(los->config().feedforward_lead_s, 0.0);
  EXPECT_EQ(los->config().cross_track_integral_gain, 0.02);
  EXPECT_FALSE(los->config().compensate_current);
  const auto* ekf = dynamic_cast<const control::EkfObserver*>(&los->observer());
  ASSERT_NE(ekf, nullptr);
  EXPECT_EQ(ekf->config().surge_disturbance_process_sigma, 800.0);
  EXPECT_EQ(ekf->config().initial_velocity_sigma, 0.5);
  EXPECT_EQ(ekf->config().initial_yaw_rate_sigma, 0.01);
  EXPECT_EQ(ekf->config().initial_disturbance_sigma, 1e4);
  EXPECT_EQ(ekf->config().initial_current_sigma, 0.0);
  // And the effective config is a fixed point.
  MessageDifferencer md;
  std::string diff;
  md.ReportDifferencesToString(&diff);
  EXPECT_TRUE(md.Compare(e, Effective(e))) << diff;
}

// ekf.measurement_noise: ADAPTIVE when no sigma is given (a fixed point of
// the effective config), FIXED when either is; the adaptive figures reach
// the filter, and BuildController reports the controller's observer.
TEST(ConfigConvertTest, EkfMeasurementNoiseModeFollowsTheGivenSigmas) {
  v1::ControllerConfig c;
  c.set_observer(v1::OBSERVER_KIND_EKF);
  c.mutable_ekf()->set_noise_time_constant_s(40);
  c.mutable_ekf()->set_max_heading_sigma_deg(3);
  const v1::ControllerConfig e = Effective(c);
  EXPECT_EQ(e.ekf().measurement_noise(), v1::MEASUREMENT_NOISE_MODE_ADAPTIVE);
  EXPECT_EQ(e.ekf().position_sigma_m(), 1.0);  // the starting value
  EXPECT_EQ(e.ekf().max_position_sigma_m(), std::sqrt(636e5 / 120e3));
  EXPECT_EQ(Effective(e).ekf().measurement_noise(), v1::MEASUREMENT_NOISE_MODE_ADAPTIVE);
  const control::StateObserver* observer = nullptr;
  auto ctl = BuildController(e, nullptr, &observer);
  ASSERT_TRUE(ctl.ok()) << ctl.status();
  const auto* ekf = dynamic_cast<const control::EkfObserver*>(observer);
  ASSERT_NE(ekf, nullptr);
  EXPECT_EQ(ekf->config().measurement_noise, control::MeasurementNoise::kAdaptive);
  EXPECT_EQ(ekf->config().noise_time_constant_s, 40.0);
  EXPECT_EQ(ekf->config().max_heading_sigma_deg, 3.0);
  EXPECT_EQ(ekf->config().max_position_sigma_m, e.ekf().max_position_sigma_m());
  for (const bool heading : {false, true}) {
    v1::ControllerConfig f;
    f.set_observer(v1::OBSERVER_KIND_EKF);
    heading ? f.mutable_ekf()->set_heading_sigma_deg(0.3)
            : f.mutable_ekf()->set_position_sigma_m(0.3);
    EXPECT_EQ(Effective(f).ekf().measurement_noise(), v1::MEASUREMENT_NOISE_MODE_FIXED);
  }
  c.mutable_ekf()->set_noise_time_constant_s(-1);
  EXPECT_EQ(EffectiveControllerConfig(c).status().code(), absl::StatusCode::kInvalidArgument);
  const v1::ControllerConfig direct = Effective(v1::ControllerConfig());
  auto direct_ctl = BuildController(direct, nullptr, &observer);
  ASSERT_TRUE(direct_ctl.ok()) << direct_ctl.status();
  EXPECT_NE(observer, nullptr);
  EXPECT_EQ(dynamic_cast<const control::EkfObserver*>(observer), nullptr);
}

TEST(ConfigConvertTest, QpIterationCapDefaultScalesWithTheControlHorizon) {
  v1::ControllerConfig c;
  c.mutable_mpc()->set_horizon(200);
  EXPECT_EQ(Effective(c).mpc().qp().max_iterations(), 3200u);  // 4 (n + m), n = m = 400
  c.mutable_mpc()->set_control_horizon(50);
  EXPECT_EQ(Effective(c).mpc().qp().max_iterations(), 800u);
  c.mutable_mpc()->set_control_horizon(5);
  EXPECT_EQ(Effective(c).mpc().qp().max_iterations(), 200u);  // the floor
  c.mutable_mpc()->mutable_qp()->set_max_iterations(30);
  EXPECT_EQ(Effective(c).mpc().qp().max_iterations(), 30u);  // explicit values are kept
}

TEST(ConfigConvertTest, PaperModeIsNotDelayCompensatedByDefault) {
  v1::ControllerConfig c;
  c.mutable_mpc()->set_linearization(v1::LINEARIZATION_MODE_PAPER);
  const v1::ControllerConfig e = Effective(c);
  EXPECT_EQ(e.mpc().linearization(), v1::LINEARIZATION_MODE_PAPER);
  ASSERT_TRUE(e.estimator().has_delay_compensated());
  EXPECT_FALSE(e.estimator().delay_compensated());
  // Explicit choices are kept.
  c.mutable_estimator()->set_delay_compensated(true);
  c.mutable_estimator()->set_compensate(false);
  const v1::ControllerConfig e2 = Effective(c);
  EXPECT_TRUE(e2.estimator().delay_compensated());
  EXPECT_FALSE(e2.estimator().compensate());
  v1::ControllerConfig l;
  l.mutable_estimator()->set_delay_compensated(false);
  EXPECT_FALSE(Effective(l).estimator().delay_compensated());
}

TEST(ConfigConvertTest, DriftAngleReferenceIsTheLtvDefaultAndRefusedInPaperModes) {
  EXPECT_TRUE(Effective(v1::ControllerConfig()).mpc().drift_angle_reference());
  v1::ControllerConfig off;
  off.mutable_mpc()->set_drift_angle_reference(false);
  EXPECT_FALSE(Effective(off).mpc().drift_angle_reference());
  for (const auto mode : {v1::LINEARIZATION_MODE_PAPER, v1::LINEARIZATION_MODE_PAPER_JACOBIAN}) {
    v1::ControllerConfig c;
    c.mutable_mpc()->set_linearization(mode);
    const v1::ControllerConfig e = Effective(c);
    ASSERT_TRUE(e.mpc().has_drift_angle_reference());
    EXPECT_FALSE(e.mpc().drift_angle_reference());
    c.mutable_mpc()->set_drift_angle_reference(true);
    const absl::StatusOr<v1::ControllerConfig> refused = EffectiveControllerConfig(c);
    EXPECT_EQ(refused.status().code(), absl::StatusCode::kInvalidArgument);
    EXPECT_EQ(refused.status().message(),
              "mpc.drift_angle_reference is for LINEARIZATION_MODE_LTV; the PAPER modes keep "
              "the paper's reference (the path tangent)");
  }
}

TEST(ConfigConvertTest, ExplicitValuesAreKept) {
  v1::ControllerConfig c;
  c.set_sample_time_s(0.25);
  c.mutable_mpc()->set_horizon(40);
  c.mutable_mpc()->set_control_horizon(1);
  c.mutable_mpc()->mutable_q()->set_x(3);
  c.mutable_mpc()->mutable_q()->set_y(0);  // explicitly zero: kept (not all zero)
  c.mutable_mpc()->mutable_q()->set_psi(10);
  c.mutable_mpc()->set_reference_gain(0.5);
  c.mutable_mpc()->set_solver(v1::SOLVER_KIND_GA);
  c.mutable_bounds()->mutable_min()->set_surge_n(-1e5);
  c.mutable_bounds()->mutable_min()->set_yaw_nm(-1e5);
  c.mutable_bounds()->mutable_max()->set_surge_n(1.5e5);
  c.mutable_bounds()->mutable_max()->set_yaw_nm(2e5);
  {
    // All six or none (a partial ship is refused: parameters_test).
    *c.mutable_ship() = test_support::PapersShip();
    c.mutable_ship()->set_m11_kg(1e5);
  }
  const v1::ControllerConfig e = Effective(c);
  EXPECT_EQ(e.sample_time_s(), 0.25);
  EXPECT_EQ(e.mpc().horizon(), 40u);
  EXPECT_EQ(e.mpc().control_horizon(), 1u);
  EXPECT_EQ(e.mpc().q().x(), 3.0);
  EXPECT_EQ(e.mpc().q().y(), 0.0);
  EXPECT_EQ(e.mpc().reference_gain(), 0.5);
  EXPECT_EQ(e.mpc().solver(), v1::SOLVER_KIND_GA);
  EXPECT_EQ(e.bounds().min().surge_n(), -1e5);
  EXPECT_EQ(e.bounds().max().yaw_nm(), 2e5);
  EXPECT_EQ(e.ship().m11_kg(), 1e5);
  EXPECT_EQ(e.ship().m22_kg(), 177.9e3);
  // Nc = 0 means N.
  c.mutable_mpc()->set_control_horizon(0);
  EXPECT_EQ(Effective(c).mpc().control_horizon(), 40u);
}

TEST(ConfigConvertTest, EffectiveIsIdempotent) {
  std::vector<v1::ControllerConfig> configs(4);
  configs[1].mutable_mpc()->set_linearization(v1::LINEARIZATION_MODE_PAPER);
  configs[1].mutable_mpc()->set_solver(v1::SOLVER_KIND_GA);
  configs[1].mutable_mpc()->set_control_horizon(1);
  configs[2].set_observer(v1::OBSERVER_KIND_EKF);
  configs[2].mutable_mpc()->mutable_rate_max()->set_surge_n(1e4);
  configs[2].mutable_estimator()->set_lowpass_time_constant_s(2.0);
  configs[3].set_kind(v1::CONTROLLER_KIND_LOS_PID);
  configs[3].mutable_los_pid()->set_lookahead_m(25);
  for (size_t i = 0; i < configs.size(); ++i) {
    const v1::ControllerConfig once = Effective(configs[i]);
    const v1::ControllerConfig twice = Effective(once);
    std::string diff;
    MessageDifferencer md;
    md.ReportDifferencesToString(&diff);
    EXPECT_TRUE(md.Compare(once, twice)) << "config " << i << ": " << diff;
  }
}

TEST(ConfigConvertTest, RejectsBadValues) {
  v1::ControllerConfig c;
  c.set_sample_time_s(kNaN);
  ExpectRejected(c, "sample_time_s");
  c.set_sample_time_s(-0.5);
  ExpectRejected(c, "sample_time_s");
  c.set_sample_time_s(61);
  ExpectRejected(c, "sample_time_s");

  c = {};
  c.mutable_mpc()->set_horizon(201);
  ExpectRejected(c, "horizon");
  c.mutable_mpc()->set_horizon(200);
  EXPECT_TRUE(EffectiveControllerConfig(c).ok());
  c.mutable_mpc()->set_horizon(10);
  c.mutable_mpc()->set_control_horizon(11);
  ExpectRejected(c, "control horizon");

  c = {};
  c.mutable_bounds()->mutable_min()->set_surge_n(1e5);
  c.mutable_bounds()->mutable_max()->set_surge_n(1e5);
  c.mutable_bounds()->mutable_min()->set_yaw_nm(-1e5);
  c.mutable_bounds()->mutable_max()->set_yaw_nm(1e5);
  ExpectRejected(c, "bounds");
  c.mutable_bounds()->mutable_min()->set_surge_n(2e5);
  ExpectRejected(c, "bounds");
  c.mutable_bounds()->mutable_min()->set_surge_n(kNaN);
  ExpectRejected(c, "bounds");

  c = {};
  c.mutable_mpc()->mutable_q()->set_x(-1);
  c.mutable_mpc()->mutable_q()->set_y(1);
  c.mutable_mpc()->mutable_q()->set_psi(1);
  ExpectRejected(c, "Q");
  c = {};
  c.mutable_mpc()->mutable_q();  // present, all zero
  ExpectRejected(c, "Q");
  c = {};
  c.mutable_mpc()->mutable_r()->set_surge(-0.1);
  c.mutable_mpc()->mutable_r()->set_yaw(0.1);
  ExpectRejected(c, "R");
  c = {};
  c.mutable_mpc()->set_terminal_weight(-2);
  ExpectRejected(c, "terminal_weight");
  c = {};
  c.mutable_mpc()->set_reference_gain(1.0);
  ExpectRejected(c, "K'");
  c.mutable_mpc()->set_reference_gain(0.99);
  EXPECT_TRUE(EffectiveControllerConfig(c).ok());
  c.mutable_mpc()->set_reference_gain(-0.1);
  ExpectRejected(c, "reference_gain");
  c = {};
  c.mutable_mpc()->mutable_rate_max()->set_yaw_nm(kInf);
  ExpectRejected(c, "rate_max");
  c = {};
  c.mutable_mpc()->mutable_rate_max()->set_surge_n(-1);
  ExpectRejected(c, "rate");

  c = {};
  c.mutable_ship()->set_d22_kgps(-5);
  ExpectRejected(c, "d22");
  c = {};
  c.mutable_ship()->set_m33_kgm2(kInf);
  ExpectRejected(c, "m33");
  c = {};
  c.mutable_estimator()->set_lowpass_time_constant_s(kNaN);
  ExpectRejected(c, "lowpass");
  c = {};
  c.mutable_direct_observer()->set_filter_time_constant_s(-0.1);
  ExpectRejected(c, "filter_time_constant");
  c = {};
  c.mutable_ekf()->set_position_sigma_m(-1);
  ExpectRejected(c, "position_sigma");
  c = {};
  c.mutable_mpc()->mutable_ga()->set_population(2);
  ExpectRejected(c, "population");

  c = {};
  c.mutable_ekf()->set_surge_disturbance_process_sigma(-1);
  ExpectRejected(c, "surge_disturbance_process_sigma");
  c = {};
  c.mutable_ekf()->set_initial_velocity_sigma_mps(kNaN);
  ExpectRejected(c, "initial_velocity_sigma_mps");
  c = {};
  c.mutable_ekf()->set_initial_yaw_rate_sigma_radps(-0.1);
  ExpectRejected(c, "initial_yaw_rate_sigma_radps");
  c = {};
  c.mutable_ekf()->set_initial_disturbance_sigma(kInf);
  ExpectRejected(c, "initial_disturbance_sigma");
  c = {};
  c.mutable_ekf()->set_initial_current_sigma_mps(-0.2);
  ExpectRejected(c, "initial_current_sigma_mps");
  c = {};
  c.mutable_los_pid()->set_max_speed_correction_mps(kNaN);
  ExpectRejected(c, "max_speed_correction_mps");
  c = {};
  c.mutable_los_pid()->set_feedforward_lead_s(-1);
  ExpectRejected(c, "feedforward_lead_s");
  c = {};
  c.mutable_los_pid()->set_cross_track_integral_gain(-0.01);
  ExpectRejected(c, "cross_track_integral_gain");
}

TEST(ConfigConvertTest, RejectsUnknownEnumValues) {
  v1::ControllerConfig c;
  c.set_kind(static_cast<v1::ControllerKind>(99));
  ExpectRejected(c, "kind");
  c = {};
  c.mutable_mpc()->set_linearization(static_cast<v1::LinearizationMode>(7));
  ExpectRejected(c, "linearization");
  c = {};
  c.mutable_mpc()->set_solver(static_cast<v1::SolverKind>(-1));
  ExpectRejected(c, "solver");
  c = {};
  c.set_observer(static_cast<v1::ObserverKind>(3));
  ExpectRejected(c, "observer");
}

TEST(ConfigConvertTest, ShipParamsAndBoundsConversions) {
  v1::ShipParameters sp;
  absl::StatusOr<control::ShipParams> p = ToShipParams(sp);
  ASSERT_TRUE(p.ok()) << p.status();
  EXPECT_EQ(p->m22, 177.9e3);
  EXPECT_EQ(p->m11, 120e3);
  sp = FromShipParams(*p);
  sp.set_m22_kg(2e5);
  p = ToShipParams(sp);
  ASSERT_TRUE(p.ok()) << p.status();
  EXPECT_EQ(p->m22, 2e5);
  const v1::ShipParameters back = FromShipParams(*p);
  EXPECT_EQ(back.m22_kg(), 2e5);
  EXPECT_EQ(back.d33_kgm2ps(), 802e4);
  sp.set_d11_kgps(-1);
  EXPECT_EQ(ToShipParams(sp).status().code(), absl::StatusCode::kInvalidArgument);
  // Some given, others 0: refused, naming the ones left 0.
  sp = {};
  sp.set_m22_kg(2e5);
  EXPECT_EQ(ToShipParams(sp).status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_NE(ToShipParams(sp).status().message().find("ship.m11_kg"), std::string::npos);

  v1::InputBounds b;
  absl::StatusOr<control::InputBounds> ib = ToInputBounds(b);
  ASSERT_TRUE(ib.ok());
  EXPECT_EQ(ib->min, control::Vector2d(-2e5, -3e5));
  EXPECT_EQ(ib->max, control::Vector2d(2e5, 3e5));
  b.mutable_min()->set_surge_n(-1e5);
  b.mutable_min()->set_yaw_nm(-2e5);
  b.mutable_max()->set_surge_n(1e5);
  b.mutable_max()->set_yaw_nm(2e5);
  ib = ToInputBounds(b);
  ASSERT_TRUE(ib.ok());
  EXPECT_EQ(ib->min, control::Vector2d(-1e5, -2e5));
  b.mutable_max()->set_yaw_nm(-3e5);
  EXPECT_EQ(ToInputBounds(b).status().code(), absl::StatusCode::kInvalidArgument);

  const control::Vector3d v(1, -2, 7.5);
  EXPECT_EQ(ToVector(ToPose(v)), v);
  const control::Vector2d u(3e4, -5e4);
  EXPECT_EQ(ToVector(ToInput(u)), u);

  v1::ControllerConfig c;
  c.mutable_mpc()->mutable_rate_max()->set_surge_n(1e4);
  const control::MpcTuning t = ToMpcTuning(Effective(c));
  EXPECT_EQ(t.q, control::Vector3d(1, 1, 100));
  EXPECT_EQ(t.r, control::Vector2d(0.001, 0.001));
  EXPECT_EQ(t.rate_max, control::Vector2d(1e4, 0));
  EXPECT_EQ(t.bounds.max, control::Vector2d(2e5, 3e5));
  EXPECT_TRUE(t.Validate().ok());
}

v1::PathSpec SegmentSpec() {
  v1::PathSpec p;
  p.mutable_start()->set_x_m(10);
  p.mutable_start()->set_y_m(20);
  p.set_start_time_s(5);
  p.add_segments()->mutable_line()->set_length_m(100);
  p.mutable_segments(0)->mutable_line()->set_speed_mps(4);
  v1::ArcSegment* arc = p.add_segments()->mutable_arc();
  arc->set_radius_m(200);
  arc->set_turn_angle_rad(std::numbers::pi);
  arc->set_speed_mps(4);
  return p;
}

v1::PathSpec WaypointSpec() {
  v1::PathSpec p;
  for (int i = 0; i < 4; ++i) {
    v1::Waypoint* w = p.add_waypoints();
    w->set_t_s(10.0 * i);
    w->set_x_m(40.0 * i);
    w->set_y_m(0);
  }
  return p;
}

TEST(ConfigConvertTest, ToReferenceFromSegmentsWaypointsOrNeither) {
  auto seg = ToReference(SegmentSpec());
  ASSERT_TRUE(seg.ok()) << seg.status();
  ASSERT_NE(*seg, nullptr);
  const control::ReferenceSample s0 = (*seg)->Sample(5.0);
  EXPECT_NEAR(s0.pose[0], 10, 1e-12);
  EXPECT_NEAR(s0.pose[1], 20, 1e-12);
  const control::ReferenceSample s1 = (*seg)->Sample(5.0 + 10.0);  // 40 m along +x
  EXPECT_NEAR(s1.pose[0], 50, 1e-9);
  EXPECT_NEAR(s1.speed, 4, 1e-12);

  auto wp = ToReference(WaypointSpec());
  ASSERT_TRUE(wp.ok()) << wp.status();
  ASSERT_NE(*wp, nullptr);
  EXPECT_NEAR((*wp)->Sample(15.0).pose[0], 60.0, 1e-9);
  EXPECT_NEAR((*wp)->Sample(15.0).speed, 4.0, 1e-9);

  auto none = ToReference(v1::PathSpec());
  ASSERT_TRUE(none.ok()) << none.status();
  EXPECT_EQ(*none, nullptr);

  v1::PathSpec both = SegmentSpec();
  both.MergeFrom(WaypointSpec());
  EXPECT_EQ(ToReference(both).status().code(), absl::StatusCode::kInvalidArgument);

  v1::PathSpec bad = SegmentSpec();
  bad.mutable_segments(0)->mutable_line()->set_length_m(-1);
  auto b = ToReference(bad);
  EXPECT_EQ(b.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_NE(b.status().message().find("path"), std::string::npos) << b.status();
  bad = SegmentSpec();
  bad.add_segments();  // neither line nor arc
  EXPECT_EQ(ToReference(bad).status().code(), absl::StatusCode::kInvalidArgument);
  bad = WaypointSpec();
  bad.mutable_waypoints(2)->set_t_s(5.0);  // not increasing
  EXPECT_EQ(ToReference(bad).status().code(), absl::StatusCode::kInvalidArgument);
}

TEST(ConfigConvertTest, BuildControllerForEveryKind) {
  auto ref = ToReference(SegmentSpec());
  ASSERT_TRUE(ref.ok());
  v1::ControllerConfig ltv, paper, ga, ekf, los;
  paper.mutable_mpc()->set_linearization(v1::LINEARIZATION_MODE_PAPER);
  ga.mutable_mpc()->set_solver(v1::SOLVER_KIND_GA);
  ga.mutable_mpc()->set_control_horizon(1);
  ekf.set_observer(v1::OBSERVER_KIND_EKF);
  los.set_kind(v1::CONTROLLER_KIND_LOS_PID);
  for (const v1::ControllerConfig* c : {&ltv, &paper, &ga, &ekf, &los}) {
    auto ctl = BuildController(Effective(*c), *ref);
    ASSERT_TRUE(ctl.ok()) << ctl.status() << " for " << c->ShortDebugString();
    control::StepInput in;
    in.t = 5.0;
    in.pose << 10, 25, 0;
    control::StepResult r;
    ASSERT_TRUE((*ctl)->Step(in, &r).ok()) << c->ShortDebugString();
    EXPECT_TRUE(r.applied.allFinite());
  }
  // Both run from previews without a path; LOS+PID needs N >= 2 of them.
  EXPECT_TRUE(BuildController(Effective(los), nullptr).ok());
  EXPECT_TRUE(BuildController(Effective(ltv), nullptr).ok());
  los.mutable_mpc()->set_horizon(1);
  const absl::Status one = BuildController(Effective(los), nullptr).status();
  EXPECT_EQ(one.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_NE(one.message().find("N >= 2"), std::string::npos) << one;
  EXPECT_TRUE(BuildController(Effective(los), *ref).ok());
}

TEST(ConfigConvertTest, MaxStepGapDefaultsAndBounds) {
  v1::ControllerConfig c;
  absl::StatusOr<v1::ControllerConfig> e = EffectiveControllerConfig(c);
  ASSERT_TRUE(e.ok()) << e.status();
  EXPECT_EQ(e->max_step_gap_s(), 60.0);
  c.set_sample_time_s(20);
  e = EffectiveControllerConfig(c);
  ASSERT_TRUE(e.ok()) << e.status();
  EXPECT_EQ(e->max_step_gap_s(), 80.0);  // 4 Ta
  c = {};
  c.set_max_step_gap_s(600);  // the library's kMaxIntegrationSpanS
  EXPECT_TRUE(EffectiveControllerConfig(c).ok());
  c.set_max_step_gap_s(0.5);  // = Ta
  EXPECT_TRUE(EffectiveControllerConfig(c).ok());
  for (double bad : {0.25, 600.5, 1e300, kNaN, kInf, -1.0}) {
    c.set_max_step_gap_s(bad);
    ExpectRejected(c, "max_step_gap_s");
  }
}

TEST(ConfigConvertTest, GaWorkPerStepIsBounded) {
  v1::ControllerConfig c;
  c.mutable_mpc()->set_solver(v1::SOLVER_KIND_GA);
  c.mutable_mpc()->mutable_ga()->set_population(400);
  c.mutable_mpc()->mutable_ga()->set_generations(500);  // 200,000: the limit
  EXPECT_TRUE(EffectiveControllerConfig(c).ok());
  c.mutable_mpc()->mutable_ga()->set_generations(501);
  ExpectRejected(c, "population x generations");
  // Each within its own range, together a CPU DoS.
  c.mutable_mpc()->mutable_ga()->set_population(10000);
  c.mutable_mpc()->mutable_ga()->set_generations(100000);
  ExpectRejected(c, "population x generations");
}

}  // namespace
}  // namespace shipctl
