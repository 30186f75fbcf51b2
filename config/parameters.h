// The one table of the controller configuration's parameters: for every
// scalar field of shipctl.v1.ControllerConfig (by its path, "mpc.horizon"),
// what an unset value becomes, the range of an accepted value, the unit and a
// one-line meaning. EffectiveControllerConfig fills the defaults and checks
// the ranges from it (the messages name the path), docs/configuration.md is
// rendered from it (shipctl_config_reference), and tests/parameters_test.cc
// checks that it covers the message exactly. Rules that are not one field's
// range (ratios, cross-field limits) are code in config_convert.cc.
#ifndef SHIPCTL_CONFIG_PARAMETERS_H_
#define SHIPCTL_CONFIG_PARAMETERS_H_

#include <limits>
#include <string>

#include "absl/status/status.h"
#include "absl/strings/string_view.h"
#include "absl/types/span.h"

#include "shipctl/v1/controller.pb.h"

namespace shipctl {

// What a field left unset takes.
enum class Unset {
  // 0 (an enum's UNSPECIFIED) takes the default. A double must be finite and
  // >= 0 before that.
  kZero,
  // A proto3 `optional` field: absent takes the default, an explicit value (0
  // too) is kept. A double must be finite and >= 0.
  kAbsent,
  // The enclosing message absent (mpc.q, mpc.r) takes the defaults of all its
  // fields; once present, an explicit 0 is kept.
  kMessageAbsent,
  // Every field of the enclosing top-level message 0 (bounds) takes the
  // defaults of all of them.
  kAllZero,
  // As kAllZero, but a message with some of its fields 0 and others not is
  // refused (InvalidArgument naming the fields left 0): the defaults describe
  // one vessel, and mixing them with another's figures (ship) makes neither.
  kAllOrNone,
  // No default: 0 is a value (mpc.rate_max: no rate bound).
  kNever,
};

inline constexpr double kUnbounded = std::numeric_limits<double>::infinity();

struct Parameter {
  absl::string_view path = {};    // field path in ControllerConfig, e.g. "mpc.ga.population"
  absl::string_view symbol = {};  // the model's name for it ("Ta", "K'"), or empty
  absl::string_view unit = {};    // SI unit, or empty
  Unset unset = Unset::kZero;
  // The default: a number, an enum value's number, 1/0 for a bool. Ignored
  // when `derive` is set.
  double default_value = 0;
  // A default computed from the fields before this one in the table (their
  // values already filled and checked), and its rule in words. Fields after
  // it are still as given (ekf.measurement_noise reads whether the EKF's
  // sigmas were given).
  double (*derive)(const v1::ControllerConfig& partial) = nullptr;
  absl::string_view rule = {};
  // Range of an accepted value (numbers only; an enum must name a value).
  double min = 0;
  double max = kUnbounded;
  bool min_open = false;
  bool max_open = false;
  // The lower bound is this field's value instead of `min`.
  absl::string_view min_field = {};
  // > 0: the range is [default / f, default x f] instead of [min, max], with
  // the default of this configuration (derived ones from its vessel).
  double default_factor = 0;
  // The range applies only with observer = EKF (otherwise only finite, >= 0).
  bool range_with_ekf_only = false;
  absl::string_view doc = {};
};

// The table, in the order EffectiveControllerConfig applies it (a derived
// default only reads fields above it).
absl::Span<const Parameter> ControllerParameters();

// The entry for `path`, or nullptr.
const Parameter* FindParameter(absl::string_view path);

// The default for an unset `p` into *c (see Unset; `input` is the
// configuration as given, for kMessageAbsent and kAllZero), after the checks
// that come with it: InvalidArgument naming p.path for a non-finite double,
// a negative one where Unset says so, or an unknown enum value.
absl::Status FillDefault(const Parameter& p, const v1::ControllerConfig& input,
                         v1::ControllerConfig* c);

// InvalidArgument naming p.path (and its symbol, range and unit) unless the
// value of `p` in `c` lies in its range.
absl::Status CheckRange(const Parameter& p, const v1::ControllerConfig& c);

// The bounds of `p`'s range in `c` (min_field and default_factor resolved;
// the openness is p.min_open / p.max_open).
struct ParameterRange {
  double lo = 0;
  double hi = kUnbounded;
};
ParameterRange RangeOf(const Parameter& p, const v1::ControllerConfig& c);

// The value of `path` in `c` as a double (bools 0/1, enums their number).
double ParameterValue(const v1::ControllerConfig& c, absl::string_view path);

// The range of `p` as the docs and the messages write it: "in [1, 200]",
// "> 0", "in [sample_time_s, 600]".
std::string RangeText(const Parameter& p);

// docs/configuration.md: the table as a Markdown reference.
std::string ConfigurationReferenceMarkdown();

}  // namespace shipctl

#endif  // SHIPCTL_CONFIG_PARAMETERS_H_
