// Counting heap allocations, for the tests that a control cycle, once warmed
// up, does not allocate (qp_solver, ekf_observer, mpc_controller), and that
// recording a step for the live view does not (step_history).
//
// Eigen allocates with malloc (not operator new), so the C allocation
// functions themselves are interposed (tests/allocation_counter.cc),
// forwarding to glibc's; operator new goes through malloc and is counted too.
// Available with glibc and without a sanitizer (sanitizers interpose malloc
// themselves); elsewhere nothing is counted and tests should skip.
#ifndef SHIPCTL_TESTS_TESTING_ALLOCATION_COUNTER_H_
#define SHIPCTL_TESTS_TESTING_ALLOCATION_COUNTER_H_

namespace shipctl::test_support {

// Whether allocations are counted in this build.
bool AllocationCountingAvailable();

// Counts the allocations of every thread made while an instance is alive.
// One instance at a time (the count is process-wide).
class AllocationCounter {
 public:
  AllocationCounter();   // resets the count and starts counting
  ~AllocationCounter();  // stops counting
  AllocationCounter(const AllocationCounter&) = delete;
  AllocationCounter& operator=(const AllocationCounter&) = delete;

  // Allocations so far (0 when counting is unavailable).
  long count() const;
};

}  // namespace shipctl::test_support

#endif  // SHIPCTL_TESTS_TESTING_ALLOCATION_COUNTER_H_
