#include "common/file.h"

#include <fstream>
#include <string>

#include "gtest/gtest.h"

#include "tests/testing/temp_dir.h"

namespace shipctl {
namespace {

TEST(ReadFileTest, ReturnsTheBytesVerbatim) {
  test_support::TempDir dir("file_test");
  const std::string path = dir.path() + "/f.bin";
  const std::string bytes("a\0b\nc\xff", 6);
  std::ofstream(path, std::ios::binary) << bytes;
  absl::StatusOr<std::string> read = ReadFile(path);
  ASSERT_TRUE(read.ok()) << read.status();
  EXPECT_EQ(*read, bytes);
}

TEST(ReadFileTest, EmptyFileIsEmpty) {
  test_support::TempDir dir("file_test");
  const std::string path = dir.path() + "/empty";
  std::ofstream(path).close();
  absl::StatusOr<std::string> read = ReadFile(path);
  ASSERT_TRUE(read.ok()) << read.status();
  EXPECT_TRUE(read->empty());
}

TEST(ReadFileTest, MissingFileIsNotFoundNamingThePath) {
  absl::StatusOr<std::string> read = ReadFile("/nonexistent/x.pem");
  EXPECT_EQ(read.status().code(), absl::StatusCode::kNotFound);
  EXPECT_EQ(read.status().message(), "cannot read '/nonexistent/x.pem'");
}

TEST(ReadFileTest, DirectoryIsNotFound) {
  test_support::TempDir dir("file_test");
  EXPECT_EQ(ReadFile(dir.path()).status().code(), absl::StatusCode::kNotFound);
}

}  // namespace
}  // namespace shipctl
