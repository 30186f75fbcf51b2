// The identification log as CSV (ship_identify's input, ship_sim --csv's
// output): a header row naming the columns, then one row per sample.
// Required columns, in any order (others are ignored):
//   t_s, x_m, y_m, psi_rad   time and the measured pose; the three pose cells
//                            all empty: no pose at that sample
//   surge_n, yaw_nm          the applied input, held until the next row
#ifndef SHIPCTL_SIM_IDENTIFICATION_LOG_H_
#define SHIPCTL_SIM_IDENTIFICATION_LOG_H_

#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "absl/strings/string_view.h"

#include "control/system_identification.h"

namespace shipctl::sim {

// Parses the CSV text. InvalidArgument naming the line and column when a
// required column is missing (all missing ones are named), a row has a
// different number of cells than the header, a cell is not a number, or
// only some of a row's pose cells are empty; no data row is an error too.
// Values are not checked here (non-finite, time order: IdentifyShip).
absl::StatusOr<std::vector<control::IdentificationSample>> ParseIdentificationCsv(
    absl::string_view text);

// The required columns, in the order ship_sim writes them.
inline constexpr const char* kIdentificationColumns[] = {"t_s",     "x_m",     "y_m",
                                                         "psi_rad", "surge_n", "yaw_nm"};

}  // namespace shipctl::sim

#endif  // SHIPCTL_SIM_IDENTIFICATION_LOG_H_
