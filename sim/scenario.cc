#include "sim/scenario.h"

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <string>

#include "absl/strings/str_cat.h"
#include "common/file.h"
#include "common/text_proto.h"
#include "config/config_convert.h"
#include "session/session.h"
#include "sim/manoeuvre.h"

namespace shipctl::sim {
namespace {

bool Finite(const shipctl::v1::Pose& p) {
  return std::isfinite(p.x_m()) && std::isfinite(p.y_m()) && std::isfinite(p.psi_rad());
}

// Whether `s` is well-formed UTF-8. The text parser accepts any bytes in a
// string ("\xff"), but proto3 strings must be UTF-8: the scenario's name is
// the session label of a remote CreateSession, which the server cannot parse.
bool IsUtf8(const std::string& s) {
  size_t i = 0;
  while (i < s.size()) {
    const unsigned char c = static_cast<unsigned char>(s[i]);
    int n = 0;
    uint32_t cp = 0;
    if (c < 0x80) {
      ++i;
      continue;
    } else if ((c & 0xE0) == 0xC0) {
      n = 1, cp = c & 0x1F;
    } else if ((c & 0xF0) == 0xE0) {
      n = 2, cp = c & 0x0F;
    } else if ((c & 0xF8) == 0xF0) {
      n = 3, cp = c & 0x07;
    } else {
      return false;
    }
    if (s.size() - i <= static_cast<size_t>(n)) return false;
    for (int j = 1; j <= n; ++j) {
      const unsigned char b = static_cast<unsigned char>(s[i + j]);
      if ((b & 0xC0) != 0x80) return false;
      cp = (cp << 6) | (b & 0x3F);
    }
    const uint32_t min_cp[] = {0, 0x80, 0x800, 0x10000};
    if (cp < min_cp[n] || cp > 0x10FFFF || (cp >= 0xD800 && cp <= 0xDFFF)) return false;
    i += static_cast<size_t>(n) + 1;
  }
  return true;
}

}  // namespace

absl::StatusOr<v1::Scenario> ParseScenario(const std::string& text) {
  v1::Scenario s;
  if (absl::Status parsed = ParseTextProto(text, &s); !parsed.ok()) {
    return absl::InvalidArgumentError(absl::StrCat("scenario: line ", parsed.message()));
  }
  return s;
}

absl::StatusOr<v1::Scenario> LoadScenarioFile(const std::string& path) {
  absl::StatusOr<std::string> text = ReadFile(path);
  if (!text.ok()) return absl::NotFoundError(absl::StrCat("cannot read scenario file ", path));
  absl::StatusOr<v1::Scenario> s = ParseScenario(*text);
  if (!s.ok()) return absl::InvalidArgumentError(absl::StrCat(path, ": ", s.status().message()));
  return s;
}

absl::StatusOr<v1::Scenario> EffectiveScenario(const v1::Scenario& scenario) {
  v1::Scenario s = scenario;
  absl::StatusOr<shipctl::v1::ControllerConfig> config = EffectiveControllerConfig(s.controller());
  if (!config.ok())
    return absl::InvalidArgumentError(absl::StrCat("controller: ", config.status().message()));
  *s.mutable_controller() = *config;
  if (!std::isfinite(s.duration_s()) || s.duration_s() <= 0 || s.duration_s() > 1e6) {
    return absl::InvalidArgumentError("duration_s must be in (0, 1e6] s");
  }
  if (!s.has_metrics_start_s()) s.set_metrics_start_s(kDefaultMetricsStartS);
  if (!std::isfinite(s.metrics_start_s()) || s.metrics_start_s() < 0) {
    return absl::InvalidArgumentError("metrics_start_s must be finite and >= 0");
  }
  if (s.rk4_substeps() == 0) s.set_rk4_substeps(kDefaultRk4Substeps);
  if (s.rk4_substeps() > 1000) return absl::InvalidArgumentError("rk4_substeps must be <= 1000");
  if (!Finite(s.initial_pose())) return absl::InvalidArgumentError("initial_pose is not finite");
  if (!IsUtf8(s.name()) || !IsUtf8(s.description())) {
    return absl::InvalidArgumentError("name and description must be UTF-8");
  }
  // PoseSensor checks finite and >= 0; a sigma near DBL_MAX would still make
  // a measurement of a finite pose infinite.
  const v1::SensorConfig& sc = s.sensors();
  for (double sigma : {sc.gnss_sigma_m(), sc.compass_sigma_deg(), sc.gnss_bias_sigma_m(),
                       sc.compass_bias_sigma_deg()}) {
    if (sigma > 1e6) return absl::InvalidArgumentError("sensors: sigmas must be <= 1e6");
  }
  // The plant defaults to the controller's nominal model (no mismatch).
  const shipctl::v1::ShipParameters& nominal = s.controller().ship();
  // A plant not given at all is the nominal model, full-model terms included.
  if (!s.has_plant()) *s.mutable_plant() = nominal;
  shipctl::v1::ShipParameters* plant = s.mutable_plant();
  if (plant->m11_kg() == 0) plant->set_m11_kg(nominal.m11_kg());
  if (plant->m22_kg() == 0) plant->set_m22_kg(nominal.m22_kg());
  if (plant->m33_kgm2() == 0) plant->set_m33_kgm2(nominal.m33_kgm2());
  if (plant->d11_kgps() == 0) plant->set_d11_kgps(nominal.d11_kgps());
  if (plant->d22_kgps() == 0) plant->set_d22_kgps(nominal.d22_kgps());
  if (plant->d33_kgm2ps() == 0) plant->set_d33_kgm2ps(nominal.d33_kgm2ps());
  if (absl::StatusOr<control::ShipParams> p = ToShipParams(*plant); !p.ok()) {
    return absl::InvalidArgumentError(absl::StrCat("plant: ", p.status().message()));
  }
  if (!s.has_plant_saturation()) *s.mutable_plant_saturation() = s.controller().bounds();
  if (absl::StatusOr<control::InputBounds> b = ToInputBounds(s.plant_saturation()); !b.ok()) {
    return absl::InvalidArgumentError(absl::StrCat("plant_saturation: ", b.status().message()));
  }
  if (s.has_manoeuvre()) {
    // An open-loop run: the manoeuvre instead of a controller and its path.
    if (absl::StatusOr<ZigZagManoeuvre> m = ZigZagManoeuvre::Create(s.manoeuvre()); !m.ok()) {
      return m.status();
    }
    return s;
  }
  absl::StatusOr<std::shared_ptr<const control::Reference>> ref = ToReference(s.path());
  if (!ref.ok()) return ref.status();
  if (*ref == nullptr) return absl::InvalidArgumentError("scenario: the path is empty");
  return s;
}

absl::StatusOr<World> BuildWorld(const v1::Scenario& s) {
  World w;
  absl::StatusOr<control::ShipParams> params = ToShipParams(s.plant());
  if (!params.ok()) return params.status();
  absl::StatusOr<control::InputBounds> sat = ToInputBounds(s.plant_saturation());
  if (!sat.ok()) return sat.status();
  control::Vector6d x0;
  x0 << s.initial_pose().x_m(), s.initial_pose().y_m(), s.initial_pose().psi_rad(),
      s.initial_velocity().u_mps(), s.initial_velocity().v_mps(), s.initial_velocity().r_radps();
  absl::StatusOr<Plant> plant = Plant::Create(*params, *sat, x0);
  if (!plant.ok()) return plant.status();
  w.plant = std::make_unique<Plant>(*std::move(plant));

  const double ta = s.controller().sample_time_s();
  w.disturbance = std::make_unique<CompositeDisturbance>();
  for (int i = 0; i < s.disturbances_size(); ++i) {
    const v1::Disturbance& d = s.disturbances(i);
    const uint64_t seed = DeriveSeed(s.seed(), static_cast<uint64_t>(i) + 1);
    switch (d.kind_case()) {
      case v1::Disturbance::kPaper: {
        auto c = PaperDisturbance::Create(d.paper().scale() == 0 ? 1.0 : d.paper().scale());
        if (!c.ok()) return c.status();
        w.disturbance->Add(*std::move(c));
        break;
      }
      case v1::Disturbance::kCurrent: {
        OceanCurrentParams p{d.current().speed_mps(),
                             d.current().direction_rad(),
                             d.current().speed_time_constant_s(),
                             d.current().speed_sigma_mps(),
                             d.current().direction_time_constant_s(),
                             d.current().direction_sigma_rad()};
        auto c = OceanCurrent::Create(p, ta, seed);
        if (!c.ok()) return c.status();
        w.disturbance->Add(*std::move(c));
        break;
      }
      case v1::Disturbance::kWaveDrift: {
        WaveDriftParams p{
            d.wave_drift().time_constant_s(),
            control::Vector2d(d.wave_drift().sigma().surge_n(), d.wave_drift().sigma().yaw_nm())};
        auto c = WaveDrift::Create(p, ta, seed);
        if (!c.ok()) return c.status();
        w.disturbance->Add(*std::move(c));
        break;
      }
      case v1::Disturbance::kConstant: {
        auto c = ConstantForce::Create(
            control::Vector2d(d.constant().force().surge_n(), d.constant().force().yaw_nm()));
        if (!c.ok()) return c.status();
        w.disturbance->Add(*std::move(c));
        break;
      }
      default:
        return absl::InvalidArgumentError(absl::StrCat("disturbance ", i, " has no kind"));
    }
  }
  const v1::SensorConfig& sc = s.sensors();
  PoseSensorParams sp{sc.gnss_sigma_m(),           sc.compass_sigma_deg(),
                      sc.gnss_bias_sigma_m(),      sc.gnss_bias_time_constant_s(),
                      sc.compass_bias_sigma_deg(), sc.compass_bias_time_constant_s(),
                      sc.dropout_probability()};
  sp.outlier_probability = sc.outlier_probability();
  sp.outlier_min_m = sc.outlier_min_m();
  sp.outlier_max_m = sc.outlier_max_m();
  // 0 (unset) is a burst of one sample; a huge count is left for Validate.
  sp.outlier_burst_max_samples = static_cast<int>(
      std::min<uint32_t>(std::max<uint32_t>(sc.outlier_burst_max_samples(), 1), 1u << 30));
  absl::StatusOr<PoseSensor> sensor = PoseSensor::Create(sp, DeriveSeed(s.seed(), 0));
  if (!sensor.ok()) return sensor.status();
  w.sensor = std::make_unique<PoseSensor>(*std::move(sensor));
  return w;
}

}  // namespace shipctl::sim
