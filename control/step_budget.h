// How long the control step running on this thread may compute, and whether
// its answer is still wanted. The caller of a step installs a StepBudget for
// its duration (ScopedStepBudget); iterative solvers that can stop early with
// a usable answer (GaSolver) poll StepBudget::Current(). Thread-local so that
// it reaches the solver through the Controller interface unchanged; with no
// budget installed the work is unbounded, as before.
#ifndef SHIPCTL_CONTROL_STEP_BUDGET_H_
#define SHIPCTL_CONTROL_STEP_BUDGET_H_

#include <algorithm>
#include <chrono>
#include <functional>
#include <utility>

namespace shipctl::control {

class StepBudget {
 public:
  using Clock = std::chrono::steady_clock;

  // `deadline`: stop once it has passed. `cancelled` (optional): polled, stop
  // once it returns true (the caller has gone); keep it cheap.
  explicit StepBudget(Clock::time_point deadline = Clock::time_point::max(),
                      std::function<bool()> cancelled = nullptr)
      : deadline_(deadline), cancelled_(std::move(cancelled)) {}

  // A budget inside `parent` (may be null): the earlier deadline, and
  // exhausted whenever the parent is.
  StepBudget(const StepBudget* parent, Clock::time_point deadline)
      : deadline_(parent != nullptr ? std::min(deadline, parent->deadline()) : deadline),
        parent_(parent) {}

  StepBudget(const StepBudget&) = delete;
  StepBudget& operator=(const StepBudget&) = delete;

  Clock::time_point deadline() const { return deadline_; }

  // True once the work should stop: past the deadline, or cancelled.
  bool Exhausted() const {
    if (deadline_ != Clock::time_point::max() && Clock::now() >= deadline_) return true;
    if (cancelled_ && cancelled_()) return true;
    return parent_ != nullptr && parent_->Exhausted();
  }

  // The budget installed on this thread, or null (unbounded).
  static const StepBudget* Current() { return current_; }

 private:
  friend class ScopedStepBudget;
  static inline thread_local const StepBudget* current_ = nullptr;

  const Clock::time_point deadline_;
  const std::function<bool()> cancelled_;
  const StepBudget* const parent_ = nullptr;
};

// Installs `budget` (not owned; may be null: unbounded) on this thread for
// the scope's life, then restores the previous one.
class ScopedStepBudget {
 public:
  explicit ScopedStepBudget(const StepBudget* budget) : previous_(StepBudget::current_) {
    StepBudget::current_ = budget;
  }
  ~ScopedStepBudget() { StepBudget::current_ = previous_; }
  ScopedStepBudget(const ScopedStepBudget&) = delete;
  ScopedStepBudget& operator=(const ScopedStepBudget&) = delete;

 private:
  const StepBudget* const previous_;
};

}  // namespace shipctl::control

#endif  // SHIPCTL_CONTROL_STEP_BUDGET_H_
