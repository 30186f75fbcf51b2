// Requests that many tests build: a session on a straight line with the
// default configuration, and steps of a ship that follows it. One definition,
// so that a change of the API's defaults is made once for every test.
#ifndef SHIPCTL_TESTS_TESTING_REQUESTS_H_
#define SHIPCTL_TESTS_TESTING_REQUESTS_H_

#include <cstdint>
#include <string>

#include "shipctl/v1/control_service.pb.h"
#include "tests/testing/requests.h"

namespace shipctl::test_support {

// CreateSession for a straight line along +x from the origin (length_m at
// speed_mps), the default controller configuration (an explicitly empty
// config message), the ship starting at the origin.
v1::CreateSessionRequest StraightLineCreate(const std::string& label = "", double length_m = 1000,
                                            double speed_mps = 4);

// The paper's ship, all six figures of ShipParameters (a partial ship is
// refused), for tests that change one of them.
v1::ShipParameters PapersShip();

// Where the k-th step's pose is: t = k * sample_time_s,
// x = speed_mps * t + x_offset_m, y = y_m, psi = psi_rad.
struct LineStep {
  double sample_time_s = 0.5;
  double speed_mps = 4;
  double x_offset_m = 0;
  double y_m = 0;
  double psi_rad = 0;
  bool want_prediction = false;
};

// Step k (seq = k) of session `id` for a ship on the line of StraightLineCreate.
v1::StepRequest StepOnLine(const std::string& id, uint64_t k, const LineStep& at = {});

}  // namespace shipctl::test_support

#endif  // SHIPCTL_TESTS_TESTING_REQUESTS_H_
