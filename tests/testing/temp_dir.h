// Test support: a fresh temporary directory, removed with its contents at
// scope exit, and a file-existence check.
#ifndef SHIPCTL_TESTS_TESTING_TEMP_DIR_H_
#define SHIPCTL_TESTS_TESTING_TEMP_DIR_H_

#include <sys/stat.h>

#include <cstdlib>
#include <string>

#include "absl/strings/str_cat.h"

namespace shipctl::test_support {

class TempDir {
 public:
  // Creates $TMPDIR/<prefix>.XXXXXX (TMPDIR defaulting to /tmp).
  explicit TempDir(const std::string& prefix) {
    const char* base = std::getenv("TMPDIR");
    std::string tmpl = absl::StrCat(base != nullptr ? base : "/tmp", "/", prefix, ".XXXXXX");
    path_ = mkdtemp(tmpl.data());
  }
  ~TempDir() { std::system(absl::StrCat("rm -rf '", path_, "'").c_str()); }
  TempDir(const TempDir&) = delete;
  TempDir& operator=(const TempDir&) = delete;
  const std::string& path() const { return path_; }

 private:
  std::string path_;
};

inline bool Exists(const std::string& path) {
  struct stat st;
  return ::stat(path.c_str(), &st) == 0;
}

}  // namespace shipctl::test_support

#endif  // SHIPCTL_TESTS_TESTING_TEMP_DIR_H_
