// ship_identify end to end: ship_sim flies sim/scenarios/zigzag.textproto and
// writes its CSV, ship_identify identifies the ship from it, and the file it
// writes parses as the ShipParameters (or vessel profile) it claims to be,
// within 10 % of the paper's ship. Bad logs exit 1 with the reason, bad usage 2.
#include <sys/wait.h>
#include <unistd.h>

#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <string>

#include "common/file.h"
#include "common/text_proto.h"
#include "config/config_convert.h"
#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include "shipctl/sim/v1/vessel.pb.h"
#include "shipctl/v1/types.pb.h"

namespace shipctl {
namespace {

using ::testing::HasSubstr;

const std::string kBin = SHIPCTL_BINARY_DIR;
const std::string kSrc = SHIPCTL_SOURCE_DIR;

// Runs a shell command; its exit code, its stdout and stderr in *output.
int RunCommand(const std::string& command, std::string* output) {
  const std::string file =
      ::testing::TempDir() + "/ship_identify_" + std::to_string(::getpid()) + "_test.out";
  const int status = std::system((command + " > " + file + " 2>&1").c_str());
  absl::StatusOr<std::string> text = ReadFile(file);
  *output = text.ok() ? *text : "";
  return WIFEXITED(status) ? WEXITSTATUS(status) : -1;
}

class ShipIdentifyTest : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    csv_ = new std::string(::testing::TempDir() + "/ship_identify_" + std::to_string(::getpid()) +
                           "_zigzag.csv");
    std::string out;
    ASSERT_EQ(RunCommand(kBin + "/sim/ship_sim --in_process --quiet --scenario=" + kSrc +
                             "/sim/scenarios/zigzag.textproto --csv=" + *csv_,
                         &out),
              0)
        << out;
  }
  static std::string* csv_;
};
std::string* ShipIdentifyTest::csv_ = nullptr;

TEST_F(ShipIdentifyTest, IdentifiesThePapersShipFromTheZigZagRun) {
  const std::string vessel_file =
      ::testing::TempDir() + "/ship_identify_" + std::to_string(::getpid()) + "_ship.textproto";
  std::string out;
  ASSERT_EQ(RunCommand(kBin + "/sim/ship_identify --log=" + *csv_ + " --out=" + vessel_file, &out),
            0)
      << out;
  EXPECT_THAT(out, HasSubstr("validation: position RMS"));
  EXPECT_THAT(out, HasSubstr("m22"));
  v1::ShipParameters ship;
  ASSERT_TRUE(ReadTextProtoFile(vessel_file, &ship).ok());
  absl::StatusOr<control::ShipParams> p = ToShipParams(ship);
  ASSERT_TRUE(p.ok()) << p.status();
  const control::ShipParams truth;  // Table 1
  EXPECT_NEAR(p->m11, truth.m11, 0.1 * truth.m11);
  EXPECT_NEAR(p->m22, truth.m22, 0.1 * truth.m22);
  EXPECT_NEAR(p->m33, truth.m33, 0.1 * truth.m33);
  EXPECT_NEAR(p->d11, truth.d11, 0.1 * truth.d11);
  EXPECT_NEAR(p->d22, truth.d22, 0.1 * truth.d22);
  EXPECT_NEAR(p->d33, truth.d33, 0.1 * truth.d33);
  EXPECT_TRUE(p->Diagonal());
  // A CreateSession configuration with it as the ship is accepted.
  v1::ControllerConfig config;
  *config.mutable_ship() = ship;
  EXPECT_TRUE(EffectiveControllerConfig(config).ok());
}

TEST_F(ShipIdentifyTest, WritesAVesselProfileWithTheIdentifiedShip) {
  const std::string vessel_file =
      ::testing::TempDir() + "/ship_identify_" + std::to_string(::getpid()) + "_vessel.textproto";
  std::string out;
  ASSERT_EQ(RunCommand(kBin + "/sim/ship_identify --model=full --log=" + *csv_ + " --out=" +
                           vessel_file + " --vessel=" + kSrc + "/sim/vessels/paper.textproto",
                       &out),
            0)
      << out;
  EXPECT_THAT(out, HasSubstr("dr_quad"));
  sim::v1::VesselProfile vessel;
  ASSERT_TRUE(ReadTextProtoFile(vessel_file, &vessel).ok());
  EXPECT_EQ(vessel.name(), "paper");
  EXPECT_EQ(vessel.sample_time_s(), 0.5);
  EXPECT_NEAR(vessel.ship().m33_kgm2(), 636e5, 0.1 * 636e5);
  EXPECT_TRUE(ToShipParams(vessel.ship()).ok());
}

TEST_F(ShipIdentifyTest, ABadLogExitsOneWithTheReason) {
  const std::string bad =
      ::testing::TempDir() + "/ship_identify_" + std::to_string(::getpid()) + "_short.csv";
  {
    std::ifstream in(*csv_);
    std::ofstream outf(bad);
    std::string line;
    for (int i = 0; i < 50 && std::getline(in, line); ++i) outf << line << "\n";
  }
  std::string out;
  EXPECT_EQ(RunCommand(kBin + "/sim/ship_identify --log=" + bad + " --out=/dev/null", &out), 1)
      << out;
  EXPECT_THAT(out, HasSubstr("INVALID_ARGUMENT: the log is too short: 49 samples with a pose"));
}

TEST_F(ShipIdentifyTest, BadUsageExitsTwo) {
  std::string out;
  EXPECT_EQ(RunCommand(kBin + "/sim/ship_identify --out=/dev/null", &out), 2) << out;
  EXPECT_THAT(out, HasSubstr("--log=FILE is required"));
  EXPECT_EQ(
      RunCommand(kBin + "/sim/ship_identify --log=" + *csv_ + " --out=/dev/null --model=cubic",
                 &out),
      2)
      << out;
  EXPECT_THAT(out, HasSubstr("--model must be diagonal or full, got 'cubic'"));
  EXPECT_EQ(RunCommand(kBin + "/sim/ship_identify --log=/nonexistent.csv --out=/dev/null", &out),
            2);
  const std::string header_only =
      ::testing::TempDir() + "/ship_identify_" + std::to_string(::getpid()) + "_columns.csv";
  std::ofstream(header_only) << "t,x,y,psi\n0,0,0,0\n";
  EXPECT_EQ(RunCommand(kBin + "/sim/ship_identify --log=" + header_only + " --out=/dev/null", &out),
            2);
  EXPECT_THAT(out, HasSubstr("the header has no column t_s, x_m, y_m, psi_rad, surge_n, yaw_nm"));
}

}  // namespace
}  // namespace shipctl
