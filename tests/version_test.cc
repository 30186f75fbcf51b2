#include "common/version.h"

#include <regex>
#include <string>

#include "absl/strings/str_cat.h"
#include "gtest/gtest.h"

namespace shipctl {
namespace {

TEST(VersionTest, ProjectVersionIsCMakes) {
  EXPECT_TRUE(std::regex_match(std::string(ProjectVersion()), std::regex(R"(\d+\.\d+\.\d+)")))
      << ProjectVersion();
  EXPECT_FALSE(GitDescribe().empty());
}

TEST(VersionTest, LineIsBinaryVersionAndDescribe) {
  EXPECT_EQ(VersionLine("ship_x"),
            absl::StrCat("ship_x ", ProjectVersion(), " (", GitDescribe(), ")"));
}

}  // namespace
}  // namespace shipctl
