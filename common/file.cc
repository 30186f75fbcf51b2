#include "common/file.h"

#include <filesystem>
#include <fstream>
#include <sstream>
#include <system_error>

#include "absl/strings/str_cat.h"

namespace shipctl {

absl::StatusOr<std::string> ReadFile(const std::string& path) {
  std::error_code error;
  // A directory opens as an ifstream on Linux, then reads as nothing.
  std::ifstream in;
  if (!std::filesystem::is_directory(path, error)) in.open(path, std::ios::binary);
  if (!in.is_open()) return absl::NotFoundError(absl::StrCat("cannot read '", path, "'"));
  std::ostringstream contents;
  contents << in.rdbuf();
  if (in.bad()) return absl::NotFoundError(absl::StrCat("cannot read '", path, "'"));
  return contents.str();
}

}  // namespace shipctl
