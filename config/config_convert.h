// The one place where protobuf configuration meets the control library:
// defaults, validation, and conversion of shipctl.v1 messages into
// shipctl::control types. Used by Session (server and in-process simulator
// alike) and by the simulator for the plant's parameters.
#ifndef SHIPCTL_CONFIG_CONFIG_CONVERT_H_
#define SHIPCTL_CONFIG_CONFIG_CONVERT_H_

#include <memory>

#include "absl/status/statusor.h"
#include "control/controller.h"
#include "control/limits.h"
#include "control/mpc_controller.h"
#include "control/observer.h"
#include "control/pose_gate.h"
#include "control/reference.h"
#include "control/types.h"

#include "shipctl/v1/controller.pb.h"
#include "shipctl/v1/path.pb.h"
#include "shipctl/v1/types.pb.h"

namespace shipctl {

// Limits of the configuration beyond one field's range; config/parameters.h
// has the table of every field's default and range, which uses them.
//
// Ranges that make a configuration steppable. Beyond them the control
// library's fixed-substep RK4 integrations (observer, estimator, EKF) or the
// EKF's covariances overflow, so a session accepted at CreateSession would
// refuse every step after its first ("the estimate would not be finite").
// EffectiveControllerConfig enforces them (InvalidArgument naming the field);
// they are generous physical ranges, from model ships of a few kilograms to
// the largest ships afloat.
inline constexpr double kMinSampleTimeS = control::kMinSampleTimeS;
inline constexpr double kMinMassKg = 10.0;  // m11, m22
inline constexpr double kMaxMassKg = 1e10;
// Sway vs surge mass (added mass makes m22 the larger, typically 1-2.5 x).
inline constexpr double kMaxMassRatio = 10.0;
// Squared radius of gyration m33 / m11, m^2: from 10 cm to 1 km.
inline constexpr double kMinGyrationSquaredM2 = 1e-2;
inline constexpr double kMaxGyrationSquaredM2 = 1e6;
// Damping time constants m11/d11, m22/d22, m33/d33: shorter ones make the
// RK4 substeps of the estimators unstable. (Longer ones, down to no damping
// at all, are fine.)
inline constexpr double kMinDampingTimeConstantS = 1e-2;
// The input bounds may not accelerate the model faster than this (the
// largest |bound| over the mass, or the yaw moment over m33).
inline constexpr double kMaxSurgeAccelerationMps2 = 10.0;
inline constexpr double kMaxYawAccelerationRadps2 = 10.0;
// Every EKF sigma within this factor of its default, both ways.
inline constexpr double kMaxEkfSigmaFactor = 1e3;

// Returns `config` with every default filled in, or InvalidArgument naming
// the first bad field (NaN/Inf, out-of-range horizon or weights, min >= max
// bounds, unknown enum values...): the defaults and ranges of the table in
// config/parameters.h, then the rules across fields. Pure function.
absl::StatusOr<v1::ControllerConfig> EffectiveControllerConfig(const v1::ControllerConfig& config);

// Limits that validation enforces.
inline constexpr int kMaxHorizon = control::kMaxHorizon;
// GA fitness evaluations per step (population x generations): a CPU bound.
inline constexpr uint64_t kMaxGaEvaluations = 200000;

// All six fields 0 take the table's defaults (paper Table 1); InvalidArgument
// for negative or non-finite values, and for some fields 0 and others not
// (naming the ones left 0). (The steppable ranges are
// EffectiveControllerConfig's: a plant may be anything positive.)
absl::StatusOr<control::ShipParams> ToShipParams(const v1::ShipParameters& p);
v1::ShipParameters FromShipParams(const control::ShipParams& p);

// Bounds: an unset message (all zero) takes the table's defaults; otherwise
// finite with min < max.
absl::StatusOr<control::InputBounds> ToInputBounds(const v1::InputBounds& b);

control::Vector3d ToVector(const v1::Pose& p);
v1::Pose ToPose(const control::Vector3d& v);
v1::Input ToInput(const control::Vector2d& v);
control::Vector2d ToVector(const v1::Input& in);

// A reference from a path spec: segments -> SegmentPath, waypoints ->
// WaypointPath, neither -> nullptr (steps must then carry previews); both ->
// InvalidArgument.
absl::StatusOr<std::shared_ptr<const control::Reference>> ToReference(const v1::PathSpec& path);

// Writes back into *path the segments or waypoints that `reference` (made by
// ToReference) was built from, exactly; replaces any path->segments and
// path->waypoints. A session keeps a long path only once, in the reference,
// and rebuilds the PathSpec for snapshots with this.
void FillPathElements(const control::Reference* reference, v1::PathSpec* path);

// The tuning part of an effective config (weights, bounds).
control::MpcTuning ToMpcTuning(const v1::ControllerConfig& effective);

// The pose gate part of an effective config (degrees converted to radians).
control::PoseGateConfig ToPoseGateConfig(const v1::ControllerConfig& effective);

// Builds the controller described by an *effective* configuration. When
// `observer` is non-null it is set to the controller's state observer (owned
// by the controller, valid as long as it), for diagnostics.
absl::StatusOr<std::unique_ptr<control::Controller>> BuildController(
    const v1::ControllerConfig& effective, std::shared_ptr<const control::Reference> reference,
    const control::StateObserver** observer = nullptr);

}  // namespace shipctl

#endif  // SHIPCTL_CONFIG_CONFIG_CONVERT_H_
