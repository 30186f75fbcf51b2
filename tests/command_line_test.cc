#include "common/command_line.h"

#include <string>
#include <set>
#include <vector>

#include "absl/flags/flag.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"

ABSL_FLAG(int, cl_count, 1, "a number");
ABSL_FLAG(bool, cl_loud, false, "a switch");
ABSL_FLAG(std::string, cl_name, "", "a string");

namespace shipctl {
namespace {

using ::testing::ElementsAre;

// Runs ParseCommandLineOrExit on {"prog", args...}.
ParsedCommandLine Parse(std::vector<std::string> args) {
  args.insert(args.begin(), "prog");
  std::vector<char*> argv;
  for (std::string& a : args) argv.push_back(a.data());
  return ParseCommandLineOrExit("prog", "usage of prog", static_cast<int>(argv.size()),
                                argv.data());
}

TEST(CommandLineTest, SetsFlagsAndKeepsPositionalArgumentsInOrder) {
  ParsedCommandLine cl = Parse({"get", "--cl_count=3", "--cl_name", "a b", "-cl_loud", "x"});
  EXPECT_THAT(cl.positional, ElementsAre("get", "x"));
  EXPECT_EQ(absl::GetFlag(FLAGS_cl_count), 3);
  EXPECT_EQ(absl::GetFlag(FLAGS_cl_name), "a b");
  EXPECT_TRUE(absl::GetFlag(FLAGS_cl_loud));
  EXPECT_EQ(cl.given, (std::set<std::string>{"cl_count", "cl_name", "cl_loud"}));

  cl = Parse({"--nocl_loud", "--", "--cl_count=9"});
  EXPECT_FALSE(absl::GetFlag(FLAGS_cl_loud));
  EXPECT_THAT(cl.positional, ElementsAre("--cl_count=9"));
  EXPECT_EQ(cl.given, (std::set<std::string>{"cl_loud"}));
}

TEST(CommandLineDeathTest, BadUsageExits2WithOneLine) {
  EXPECT_EXIT(Parse({"--no_such_flag=1"}), testing::ExitedWithCode(2),
              "^prog: unknown flag --no_such_flag \\(see --help\\)\n$");
  EXPECT_EXIT(Parse({"--cl_count=many"}), testing::ExitedWithCode(2),
              "prog: bad value 'many' for --cl_count");
  EXPECT_EXIT(Parse({"--cl_count"}), testing::ExitedWithCode(2),
              "prog: flag --cl_count needs a value");
  EXPECT_EXIT(Parse({"--nocl_count"}), testing::ExitedWithCode(2), "unknown flag --nocl_count");
}

TEST(CommandLineDeathTest, VersionAndHelpExit0) {
  EXPECT_EXIT(Parse({"--version"}), testing::ExitedWithCode(0), "");
  EXPECT_EXIT(Parse({"--help"}), testing::ExitedWithCode(0), "");
  EXPECT_EXIT(Parse({"-h", "--no_such_flag"}), testing::ExitedWithCode(2), "unknown flag");
}

TEST(CommandLineTest, UsageErrorReturns2) {
  testing::internal::CaptureStderr();
  EXPECT_EQ(UsageError("prog", "--x is required"), kExitUsage);
  EXPECT_EQ(testing::internal::GetCapturedStderr(), "prog: --x is required (see --help)\n");
}

}  // namespace
}  // namespace shipctl
