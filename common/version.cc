#include "common/version.h"

#include "absl/strings/str_cat.h"
#include "common/version_info.h"

namespace shipctl {

absl::string_view ProjectVersion() { return SHIPCTL_PROJECT_VERSION; }

absl::string_view GitDescribe() { return SHIPCTL_GIT_DESCRIBE; }

std::string VersionLine(absl::string_view binary) {
  return absl::StrCat(binary, " ", ProjectVersion(), " (", GitDescribe(), ")");
}

}  // namespace shipctl
