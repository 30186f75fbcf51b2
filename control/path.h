// Reference paths (docs/design.md, "Scenario", proto/shipctl/v1/path.proto): a
// sequence of lines and arcs flown at given speeds, or time-stamped waypoints
// interpolated with a C1 cubic Hermite (Catmull-Rom) spline in time.
//
// Conventions: NED, position derivative = speed * (cos psi, sin psi); a
// positive arc turn angle turns with increasing psi. Headings are continuous
// (unwrapped): after the paper's +2*pi circle psi = 2*pi. Sampling is pure,
// allocation-free and O(log n) in the number of segments or waypoints (plus
// at most 32 spline evaluations inside a waypoint interval that turns by
// more than pi/4), so the server may sample a path from its control loop.
// Memory is linear and small: 48 + 32 bytes a segment, about 33 a waypoint.
#ifndef SHIPCTL_CONTROL_PATH_H_
#define SHIPCTL_CONTROL_PATH_H_

#include <memory>
#include <variant>
#include <vector>

#include "absl/status/statusor.h"

#include "control/reference.h"
#include "control/types.h"

namespace shipctl::control {

// A straight leg along the current heading.
struct LineSegmentSpec {
  double length_m = 0.0;   // > 0
  double speed_mps = 0.0;  // > 0
};

// A circular arc; turn_angle_rad > 0 turns with increasing psi (starboard).
struct ArcSegmentSpec {
  double radius_m = 0.0;        // > 0
  double turn_angle_rad = 0.0;  // signed, non-zero
  double speed_mps = 0.0;       // > 0
};

using PathSegmentSpec = std::variant<LineSegmentSpec, ArcSegmentSpec>;

// A time-stamped position; the heading follows from the interpolated velocity.
struct WaypointSpec {
  double t_s = 0.0;
  double x_m = 0.0;
  double y_m = 0.0;
};

// Lines and arcs flown back to back from a start pose. Pose and heading are
// continuous at the joins; the speed may step (the paper's 4 -> 3.867 m/s).
// Before start_time_s the start pose is held with speed 0; after the last
// segment the path continues straight at the last segment's speed.
class SegmentPath : public Reference {
 public:
  // start_pose = [x, y, psi] at start_time_s. InvalidArgument when a number
  // is not finite, a length, radius or speed is not > 0, a turn angle is 0,
  // or there are no segments.
  static absl::StatusOr<std::unique_ptr<SegmentPath>> Create(const Vector3d& start_pose,
                                                             double start_time_s,
                                                             std::vector<PathSegmentSpec> segments);

  ReferenceSample Sample(double t) const override;

  double start_time_s() const { return pieces_.front().t0; }
  // Time at which the last specified segment ends (extrapolation after it).
  double end_time_s() const { return pieces_.back().t0; }
  // Number of specified segments (without the straight extrapolation).
  int segment_count() const { return static_cast<int>(pieces_.size()) - 1; }

  // What Create was given, exactly (a session's snapshot is rebuilt from
  // these instead of keeping a second copy of a long path).
  const Vector3d& start_pose() const { return pieces_.front().pose0; }
  const std::vector<PathSegmentSpec>& segments() const { return specs_; }

  // Heap bytes held for n segments (exact up to the allocator's rounding):
  // what a session's memory accounting charges for the path.
  static size_t HeapBytes(size_t n);

 private:
  // One piece of constant speed and curvature; the last one is the
  // unbounded straight extrapolation. The arc centre is recomputed when
  // sampling rather than stored: the path's memory is per segment.
  struct Piece {
    double t0;         // start time
    Vector3d pose0;    // pose at t0
    double speed;      // m/s
    double curvature;  // signed 1/m; 0 for lines
  };
  SegmentPath() = default;
  static Vector2d Centre(const Piece& p);
  static Vector3d PoseOnPiece(const Piece& p, double t);

  std::vector<Piece> pieces_;
  std::vector<PathSegmentSpec> specs_;
};

// Time-stamped waypoints joined by a cubic Hermite spline with Catmull-Rom
// tangents for non-uniform times, m_i = (p_{i+1} - p_{i-1}) / (t_{i+1} - t_{i-1}),
// and one-sided tangents at the ends; position and velocity are continuous
// (C1). Heading = atan2 of the velocity, unwrapped continuously (held where
// the velocity vanishes); speed, yaw rate and curvature come from the first
// and second derivatives. Before the first waypoint its position is held
// with speed 0; after the last the path continues straight at the end
// velocity.
class WaypointPath : public Reference {
 public:
  // InvalidArgument with fewer than 2 waypoints, non-finite values, or
  // times that are not strictly increasing.
  static absl::StatusOr<std::unique_ptr<WaypointPath>> Create(std::vector<WaypointSpec> waypoints);

  ReferenceSample Sample(double t) const override;

  double start_time_s() const { return times_.front(); }
  double end_time_s() const { return times_.back(); }

  // The waypoints Create was given, exactly.
  int size() const { return static_cast<int>(times_.size()); }
  WaypointSpec waypoint(int i) const { return {times_[i], points_[i][0], points_[i][1]}; }

  // Heap bytes held for n waypoints (exact up to the allocator's rounding):
  // 8 (time) + 16 (position) + 8 (heading) bytes and one bit per waypoint.
  static size_t HeapBytes(size_t n);

 private:
  // The heading is unwrapped along kSubsamples + 1 points per interval, so
  // that Sample can put atan2 onto the right branch even when an interval
  // turns by more than pi. Only each interval's first unwrapped heading is
  // kept (a full table cost 33 doubles a waypoint); Sample re-walks the
  // interval from it when the shortcut below does not apply.
  static constexpr int kSubsamples = 32;

  WaypointPath() = default;
  // dp/dt at waypoint i (Catmull-Rom; one-sided at the ends).
  Vector2d Tangent(int i) const;
  // Position, velocity and acceleration on interval i at time t.
  void Evaluate(int i, double t, Vector2d* p, Vector2d* v, Vector2d* a) const;
  // atan2 of the velocity at subsample j of interval i, NaN where it vanishes.
  double RawHeading(int i, int j) const;
  // The unwrapped heading at the subsample of interval i nearest to s.
  double TabulatedHeading(int i, double s) const;

  std::vector<double> times_;
  std::vector<Vector2d> points_;
  std::vector<double> heading0_;  // unwrapped heading at each interval's start
  // Whether all of interval i's unwrapped subsample headings lie within
  // pi/4 of heading0_[i] (then heading0_[i] is a safe unwrapping reference).
  std::vector<bool> narrow_;
  double heading_end_ = 0.0;  // the last subsample's unwrapped heading
};

// Fills *out with n samples of `ref` at t0 + i*dt, i = 0..n-1 (resized to n;
// no allocation when out already has the capacity). n <= 0 leaves it empty.
void Preview(const Reference& ref, double t0, double dt, int n, std::vector<ReferenceSample>* out);

}  // namespace shipctl::control

#endif  // SHIPCTL_CONTROL_PATH_H_
