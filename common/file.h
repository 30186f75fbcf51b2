// Reading a whole file.
#ifndef SHIPCTL_COMMON_FILE_H_
#define SHIPCTL_COMMON_FILE_H_

#include <string>

#include "absl/status/statusor.h"

namespace shipctl {

// The file's bytes. NotFound ("cannot read 'PATH'") when it cannot be opened
// or read.
absl::StatusOr<std::string> ReadFile(const std::string& path);

}  // namespace shipctl

#endif  // SHIPCTL_COMMON_FILE_H_
