// The identification log's CSV (sim/identification_log.h): columns found by
// name in any order, extra columns ignored, a missing pose, and each
// malformed file's error.
#include "sim/identification_log.h"

#include <cmath>
#include <string>

#include <gmock/gmock.h>
#include <gtest/gtest.h>

namespace shipctl::sim {
namespace {

using ::testing::HasSubstr;

TEST(IdentificationLogTest, ReadsColumnsByNameInAnyOrder) {
  const std::string csv =
      "yaw_nm,extra,t_s,psi_rad,x_m,surge_n,y_m\n"
      "5,9,0.0,0.1,1,100,2\n"
      "6,9,0.5,,,200,\n"
      "7,9,1.25,0.2,3,300,4\r\n";
  absl::StatusOr<std::vector<control::IdentificationSample>> log = ParseIdentificationCsv(csv);
  ASSERT_TRUE(log.ok()) << log.status();
  ASSERT_EQ(log->size(), 3u);
  EXPECT_EQ((*log)[0].t, 0.0);
  EXPECT_EQ((*log)[0].pose, control::Vector3d(1, 2, 0.1));
  EXPECT_TRUE((*log)[0].pose_valid);
  EXPECT_EQ((*log)[0].tau, control::Vector2d(100, 5));
  EXPECT_FALSE((*log)[1].pose_valid);
  EXPECT_EQ((*log)[1].tau, control::Vector2d(200, 6));
  EXPECT_EQ((*log)[2].t, 1.25);
  EXPECT_EQ((*log)[2].pose, control::Vector3d(3, 4, 0.2));
}

void ExpectError(const std::string& csv, const std::string& message) {
  absl::StatusOr<std::vector<control::IdentificationSample>> log = ParseIdentificationCsv(csv);
  ASSERT_FALSE(log.ok());
  EXPECT_EQ(log.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(std::string(log.status().message()), HasSubstr(message));
}

TEST(IdentificationLogTest, MalformedFilesAreRefused) {
  ExpectError("", "the log is empty (no header row)");
  ExpectError("t,x,y,psi,tau_u,tau_r\n0,0,0,0,0,0\n",
              "line 1: the header has no column t_s, x_m, y_m, psi_rad, surge_n, yaw_nm");
  ExpectError("t_s,x_m,y_m,psi_rad,surge_n\n0,0,0,0,0\n", "the header has no column yaw_nm");
  ExpectError("t_s,x_m,y_m,psi_rad,surge_n,yaw_nm\n", "the log has no data rows");
  ExpectError("t_s,x_m,y_m,psi_rad,surge_n,yaw_nm\n0,0,0,0,0,0\n1,0,0,0,0\n",
              "line 3: 5 cells, the header has 6");
  ExpectError("t_s,x_m,y_m,psi_rad,surge_n,yaw_nm\n0,0,abc,0,0,0\n",
              "line 2: column y_m: 'abc' is not a number");
  ExpectError("t_s,x_m,y_m,psi_rad,surge_n,yaw_nm\n0,0,0,0,,0\n",
              "line 2: column surge_n: '' is not a number");
  ExpectError("t_s,x_m,y_m,psi_rad,surge_n,yaw_nm\n0,1,,0,0,0\n",
              "line 2: x_m, y_m, psi_rad must be all given or all empty");
}

// Non-finite values are the identification's to refuse, with the sample named.
TEST(IdentificationLogTest, NonFiniteCellsParseForTheIdentificationToRefuse) {
  absl::StatusOr<std::vector<control::IdentificationSample>> log =
      ParseIdentificationCsv("t_s,x_m,y_m,psi_rad,surge_n,yaw_nm\n0,nan,0,0,inf,0\n");
  ASSERT_TRUE(log.ok()) << log.status();
  EXPECT_TRUE(std::isnan((*log)[0].pose[0]));
  EXPECT_TRUE(std::isinf((*log)[0].tau[0]));
}

}  // namespace
}  // namespace shipctl::sim
