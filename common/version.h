// The version line every shipctl binary prints for --version.
#ifndef SHIPCTL_COMMON_VERSION_H_
#define SHIPCTL_COMMON_VERSION_H_

#include <string>

#include "absl/strings/string_view.h"

namespace shipctl {

// The project version of CMake's project(VERSION), e.g. "0.1.0".
absl::string_view ProjectVersion();

// `git describe --tags --always --dirty` of the source tree when it was
// configured; "unknown" when it was not a git checkout.
absl::string_view GitDescribe();

// "<binary> <project version> (<git describe>)", no newline.
std::string VersionLine(absl::string_view binary);

}  // namespace shipctl

#endif  // SHIPCTL_COMMON_VERSION_H_
