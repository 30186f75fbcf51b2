// Limits and shared defaults of the control library's configuration, in one
// place: the library validates its own config structs against them, and the
// configuration layer (config/parameters.h) builds its table from them, so
// the two never disagree.
#ifndef SHIPCTL_CONTROL_LIMITS_H_
#define SHIPCTL_CONTROL_LIMITS_H_

namespace shipctl::control {

// Sample time Ta, s. Below 1 ms (1 kHz) the fixed-substep RK4 integrations
// of the observers and estimators leave double range for realistic ships;
// above 60 s the model's predictions are meaningless.
inline constexpr double kDefaultSampleTimeS = 0.5;
inline constexpr double kMinSampleTimeS = 1e-3;
inline constexpr double kMaxSampleTimeS = 60.0;

// Prediction horizon N (and control horizon Nc <= N), samples.
inline constexpr int kMaxHorizon = 200;

// Whether `ta` lies in [kMinSampleTimeS, kMaxSampleTimeS] (false for NaN).
inline bool ValidSampleTime(double ta) { return ta >= kMinSampleTimeS && ta <= kMaxSampleTimeS; }

}  // namespace shipctl::control

#endif  // SHIPCTL_CONTROL_LIMITS_H_
