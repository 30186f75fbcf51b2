#include "common/file.h"

#include <fstream>
#include <sstream>

#include "absl/strings/str_cat.h"

namespace shipctl {

absl::StatusOr<std::string> ReadFile(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) return absl::NotFoundError(absl::StrCat("cannot read '", path, "'"));
  std::ostringstream contents;
  contents << in.rdbuf();
  // A directory opens but does not read.
  if (in.bad() || (in.fail() && !in.eof())) {
    return absl::NotFoundError(absl::StrCat("cannot read '", path, "'"));
  }
  return contents.str();
}

}  // namespace shipctl
