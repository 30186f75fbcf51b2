#include "control/path.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <numbers>
#include <utility>

#include "absl/strings/str_cat.h"

#include "control/angles.h"

namespace shipctl::control {
namespace {

// Below this speed (m/s) the direction of the waypoint velocity is undefined
// and the heading is held.
constexpr double kMinHeadingSpeed = 1e-9;
constexpr double kPi = std::numbers::pi;

bool Finite(double v) { return std::isfinite(v); }

absl::Status ValidateSegment(const PathSegmentSpec& spec, int index, double* length, double* speed,
                             double* curvature) {
  if (const auto* line = std::get_if<LineSegmentSpec>(&spec)) {
    if (!Finite(line->length_m) || line->length_m <= 0) {
      return absl::InvalidArgumentError(
          absl::StrCat("path segment ", index, ": line length must be finite and > 0"));
    }
    if (!Finite(line->speed_mps) || line->speed_mps <= 0) {
      return absl::InvalidArgumentError(
          absl::StrCat("path segment ", index, ": line speed must be finite and > 0"));
    }
    *length = line->length_m;
    *speed = line->speed_mps;
    *curvature = 0.0;
    return absl::OkStatus();
  }
  const auto& arc = std::get<ArcSegmentSpec>(spec);
  if (!Finite(arc.radius_m) || arc.radius_m <= 0) {
    return absl::InvalidArgumentError(
        absl::StrCat("path segment ", index, ": arc radius must be finite and > 0"));
  }
  if (!Finite(arc.turn_angle_rad) || arc.turn_angle_rad == 0) {
    return absl::InvalidArgumentError(
        absl::StrCat("path segment ", index, ": arc turn angle must be finite and non-zero"));
  }
  if (!Finite(arc.speed_mps) || arc.speed_mps <= 0) {
    return absl::InvalidArgumentError(
        absl::StrCat("path segment ", index, ": arc speed must be finite and > 0"));
  }
  *length = arc.radius_m * std::abs(arc.turn_angle_rad);
  *speed = arc.speed_mps;
  *curvature = (arc.turn_angle_rad > 0 ? 1.0 : -1.0) / arc.radius_m;
  return absl::OkStatus();
}

}  // namespace

// ---------------------------------------------------------------------------
// SegmentPath

absl::StatusOr<std::unique_ptr<SegmentPath>> SegmentPath::Create(
    const Vector3d& start_pose, double start_time_s, std::vector<PathSegmentSpec> segments) {
  if (!start_pose.allFinite() || !Finite(start_time_s)) {
    return absl::InvalidArgumentError("path start pose and start time must be finite");
  }
  if (segments.empty()) {
    return absl::InvalidArgumentError("segment path needs at least one segment");
  }
  std::unique_ptr<SegmentPath> path(new SegmentPath());
  path->pieces_.reserve(segments.size() + 1);
  double t = start_time_s;
  Vector3d pose = start_pose;
  for (int i = 0; i < static_cast<int>(segments.size()); ++i) {
    double length = 0, speed = 0, curvature = 0;
    if (absl::Status s = ValidateSegment(segments[i], i, &length, &speed, &curvature); !s.ok()) {
      return s;
    }
    const double duration = length / speed;
    if (!Finite(duration) || !Finite(t + duration)) {
      return absl::InvalidArgumentError(
          absl::StrCat("path segment ", i, ": duration length/speed is not finite"));
    }
    Piece piece{t, pose, speed, curvature};
    path->pieces_.push_back(piece);
    t += duration;
    pose = PoseOnPiece(piece, t);
  }
  // Straight extrapolation after the last segment at the last speed.
  path->pieces_.push_back(Piece{t, pose, path->pieces_.back().speed, 0.0});
  path->specs_ = std::move(segments);
  path->specs_.shrink_to_fit();
  return path;
}

size_t SegmentPath::HeapBytes(size_t n) {
  return sizeof(SegmentPath) + (n + 1) * sizeof(Piece) + n * sizeof(PathSegmentSpec);
}

Vector2d SegmentPath::Centre(const Piece& p) {
  // 1/kappa to the side of the turn: (x0, y0) + (-sin psi0, cos psi0) / kappa.
  return p.pose0.head<2>() + Vector2d(-std::sin(p.pose0[2]), std::cos(p.pose0[2])) / p.curvature;
}

Vector3d SegmentPath::PoseOnPiece(const Piece& p, double t) {
  const double s = p.speed * (t - p.t0);  // distance along the piece
  const double psi0 = p.pose0[2];
  if (p.curvature == 0) {
    return Vector3d(p.pose0[0] + s * std::cos(psi0), p.pose0[1] + s * std::sin(psi0), psi0);
  }
  const double psi = psi0 + p.curvature * s;
  const Vector2d centre = Centre(p);
  return Vector3d(centre[0] + std::sin(psi) / p.curvature, centre[1] - std::cos(psi) / p.curvature,
                  psi);
}

ReferenceSample SegmentPath::Sample(double t) const {
  ReferenceSample out;
  out.t = t;
  if (!(t >= pieces_.front().t0)) {  // before the start (or NaN): hold
    out.pose = pieces_.front().pose0;
    return out;
  }
  const auto it = std::upper_bound(pieces_.begin(), pieces_.end(), t,
                                   [](double time, const Piece& p) { return time < p.t0; });
  const Piece& p = *(it - 1);
  out.pose = PoseOnPiece(p, t);
  out.speed = p.speed;
  out.curvature = p.curvature;
  out.yaw_rate = p.speed * p.curvature;
  return out;
}

// ---------------------------------------------------------------------------
// WaypointPath

absl::StatusOr<std::unique_ptr<WaypointPath>> WaypointPath::Create(
    std::vector<WaypointSpec> waypoints) {
  const int n = static_cast<int>(waypoints.size());
  if (n < 2) {
    return absl::InvalidArgumentError("waypoint path needs at least 2 waypoints");
  }
  for (int i = 0; i < n; ++i) {
    const WaypointSpec& w = waypoints[i];
    if (!Finite(w.t_s) || !Finite(w.x_m) || !Finite(w.y_m)) {
      return absl::InvalidArgumentError(absl::StrCat("waypoint ", i, " is not finite"));
    }
    if (i > 0 && !(w.t_s > waypoints[i - 1].t_s)) {
      return absl::InvalidArgumentError(
          absl::StrCat("waypoint times must be strictly increasing (waypoint ", i, ")"));
    }
  }
  std::unique_ptr<WaypointPath> path(new WaypointPath());
  path->times_.reserve(n);
  path->points_.reserve(n);
  for (const WaypointSpec& w : waypoints) {
    path->times_.push_back(w.t_s);
    path->points_.emplace_back(w.x_m, w.y_m);
  }
  // Unwrap the heading along the subsamples of all intervals in order: raw
  // atan2 (NaN where the velocity vanishes), holding the previous value over
  // a gap; the first value is the first defined raw heading.
  double first = 0.0;
  bool found = false;
  for (int i = 0; i < n - 1 && !found; ++i) {
    for (int j = 0; j <= kSubsamples && !found; ++j) {
      const double r = path->RawHeading(i, j);
      if (!std::isnan(r)) {
        first = r;
        found = true;
      }
    }
  }
  path->heading0_.resize(n - 1);
  path->narrow_.resize(n - 1);
  double prev = first;
  for (int i = 0; i < n - 1; ++i) {
    bool narrow = true;
    for (int j = 0; j <= kSubsamples; ++j) {
      const double r = path->RawHeading(i, j);
      prev = std::isnan(r) ? prev : UnwrapNear(r, prev);
      if (j == 0) path->heading0_[i] = prev;
      narrow = narrow && std::abs(prev - path->heading0_[i]) <= kPi / 4;
    }
    path->narrow_[i] = narrow;
  }
  path->heading_end_ = prev;
  return path;
}

size_t WaypointPath::HeapBytes(size_t n) {
  const size_t intervals = n > 0 ? n - 1 : 0;
  return sizeof(WaypointPath) + n * (sizeof(double) + sizeof(Vector2d)) +
         intervals * sizeof(double) + (intervals + 63) / 64 * 8;
}

Vector2d WaypointPath::Tangent(int i) const {
  const int last = static_cast<int>(times_.size()) - 1;
  const int lo = i > 0 ? i - 1 : 0;
  const int hi = i < last ? i + 1 : last;
  return (points_[hi] - points_[lo]) / (times_[hi] - times_[lo]);
}

double WaypointPath::RawHeading(int i, int j) const {
  const double h = times_[i + 1] - times_[i];
  Vector2d p, v, a;
  Evaluate(i, times_[i] + h * j / kSubsamples, &p, &v, &a);
  return v.norm() > kMinHeadingSpeed ? std::atan2(v[1], v[0])
                                     : std::numeric_limits<double>::quiet_NaN();
}

void WaypointPath::Evaluate(int i, double t, Vector2d* p, Vector2d* v, Vector2d* a) const {
  const double h = times_[i + 1] - times_[i];
  const double s = (t - times_[i]) / h;
  const Vector2d& p0 = points_[i];
  const Vector2d& p1 = points_[i + 1];
  const Vector2d m0 = h * Tangent(i);
  const Vector2d m1 = h * Tangent(i + 1);
  const double s2 = s * s, s3 = s2 * s;
  // Cubic Hermite basis h00, h10, h01, h11 and their derivatives in s.
  *p = (2 * s3 - 3 * s2 + 1) * p0 + (s3 - 2 * s2 + s) * m0 + (-2 * s3 + 3 * s2) * p1 +
       (s3 - s2) * m1;
  *v = ((6 * s2 - 6 * s) * p0 + (3 * s2 - 4 * s + 1) * m0 + (-6 * s2 + 6 * s) * p1 +
        (3 * s2 - 2 * s) * m1) /
       h;
  *a = ((12 * s - 6) * p0 + (6 * s - 4) * m0 + (-12 * s + 6) * p1 + (6 * s - 2) * m1) / (h * h);
}

double WaypointPath::TabulatedHeading(int i, double s) const {
  const int j = std::clamp(static_cast<int>(std::lround(s * kSubsamples)), 0, kSubsamples);
  // The unwrapping of Create, replayed from the interval's start.
  double prev = heading0_[i];
  for (int k = 1; k <= j; ++k) {
    const double r = RawHeading(i, k);
    if (!std::isnan(r)) prev = UnwrapNear(r, prev);
  }
  return prev;
}

ReferenceSample WaypointPath::Sample(double t) const {
  ReferenceSample out;
  out.t = t;
  const int n = static_cast<int>(times_.size());
  if (!(t >= times_.front())) {  // before the first waypoint (or NaN): hold
    out.pose << points_.front(), heading0_.front();
    return out;
  }
  if (t >= times_.back()) {  // straight extrapolation at the end velocity
    const Vector2d m = Tangent(n - 1);
    out.pose << points_.back() + m * (t - times_.back()), heading_end_;
    out.speed = m.norm();
    return out;
  }
  const int i = std::min(
      static_cast<int>(std::upper_bound(times_.begin(), times_.end(), t) - times_.begin()) - 1,
      n - 2);
  Vector2d p, v, a;
  Evaluate(i, t, &p, &v, &a);
  const double s = (t - times_[i]) / (times_[i + 1] - times_[i]);
  const double speed = v.norm();
  out.pose.head<2>() = p;
  out.speed = speed;
  if (speed > kMinHeadingSpeed) {
    const double raw = std::atan2(v[1], v[0]);
    // Every subsample heading of a narrow interval is within pi/4 of its
    // first, so a branch within 3pi/4 of the first is within pi of the
    // nearest subsample's too: the one the subsample would pick.
    double psi = UnwrapNear(raw, heading0_[i]);
    if (!narrow_[i] || !(std::abs(psi - heading0_[i]) < 0.7 * kPi)) {
      psi = UnwrapNear(raw, TabulatedHeading(i, s));
    }
    out.pose[2] = psi;
    // psi_dot = (v x a) / |v|^2, curvature = psi_dot / |v|.
    out.yaw_rate = (v[0] * a[1] - v[1] * a[0]) / (speed * speed);
    out.curvature = out.yaw_rate / speed;
  } else {
    out.pose[2] = TabulatedHeading(i, s);
  }
  return out;
}

// ---------------------------------------------------------------------------

void Preview(const Reference& ref, double t0, double dt, int n, std::vector<ReferenceSample>* out) {
  if (n <= 0) {
    out->clear();
    return;
  }
  out->resize(static_cast<size_t>(n));
  for (int i = 0; i < n; ++i) (*out)[i] = ref.Sample(t0 + i * dt);
}

}  // namespace shipctl::control
