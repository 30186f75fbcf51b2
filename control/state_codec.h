// A flat, exact encoding of a controller's dynamic state as doubles: the
// rollback point of a step, and the layout of session snapshots of formats
// 1 and 2, which are still read (snapshots are written typed since format 3:
// controller_state.h). The layout is defined by the order of Put/Get calls
// in each class's SaveState/RestoreState and by its configuration; a change
// to it must keep those snapshots readable (tests/data has format-2 ones).
#ifndef SHIPCTL_CONTROL_STATE_CODEC_H_
#define SHIPCTL_CONTROL_STATE_CODEC_H_

#include <cmath>
#include <cstddef>
#include <vector>

#include "absl/status/status.h"
#include "absl/types/span.h"
#include <Eigen/Core>

namespace shipctl::control {

class StateWriter {
 public:
  explicit StateWriter(std::vector<double>* out) : out_(out) {}
  void Put(double v) { out_->push_back(v); }
  void Put(bool v) { out_->push_back(v ? 1.0 : 0.0); }
  template <typename Derived>
  void Put(const Eigen::MatrixBase<Derived>& m) {
    for (Eigen::Index j = 0; j < m.cols(); ++j) {
      for (Eigen::Index i = 0; i < m.rows(); ++i) out_->push_back(m(i, j));
    }
  }

 private:
  std::vector<double>* out_;
};

// Reads in the order written; any read past the end, a flag other than 0 or
// 1, and a final Finish() with values left over, is an InvalidArgument (a
// snapshot of another layout, or corrupt). Whether the values make sense
// (finite, consistent) is for each RestoreState to check.
class StateReader {
 public:
  explicit StateReader(absl::Span<const double> in) : in_(in) {}
  bool Get(double* v) {
    if (pos_ >= in_.size()) return ok_ = false;
    *v = in_[pos_++];
    return true;
  }
  // A flag must be exactly 0 or 1 (what Put writes); anything else (NaN,
  // 0.5) is a corrupt snapshot and fails like a read past the end.
  bool Get(bool* v) {
    double d;
    if (!Get(&d)) return false;
    if (d != 0.0 && d != 1.0) return ok_ = false;
    *v = d != 0.0;
    return true;
  }
  template <typename Derived>
  bool Get(Eigen::MatrixBase<Derived>* m) {
    for (Eigen::Index j = 0; j < m->cols(); ++j) {
      for (Eigen::Index i = 0; i < m->rows(); ++i) {
        if (!Get(&m->derived()(i, j))) return false;
      }
    }
    return true;
  }
  bool ok() const { return ok_; }
  absl::Status Finish() const {
    if (!ok_ || pos_ != in_.size()) {
      return absl::InvalidArgumentError("controller state does not match the configuration");
    }
    return absl::OkStatus();
  }

 private:
  absl::Span<const double> in_;
  size_t pos_ = 0;
  bool ok_ = true;
};

}  // namespace shipctl::control

#endif  // SHIPCTL_CONTROL_STATE_CODEC_H_
