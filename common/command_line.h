// The command line of every shipctl binary: absl flags, one set of exit
// codes, --version and --help.
//
// Exit codes: 0 ok, 1 runtime failure, 2 bad usage (unknown flag, missing
// required flag, bad value, unknown command).
#ifndef SHIPCTL_COMMON_COMMAND_LINE_H_
#define SHIPCTL_COMMON_COMMAND_LINE_H_

#include <set>
#include <string>
#include <vector>

#include "absl/strings/string_view.h"

namespace shipctl {

inline constexpr int kExitOk = 0;
inline constexpr int kExitFailure = 1;
inline constexpr int kExitUsage = 2;

// The line every --help ends with.
inline constexpr char kExitCodesHelp[] =
    "exit codes: 0 ok, 1 runtime failure, 2 bad usage (unknown flag, missing required flag, bad "
    "value)";

struct ParsedCommandLine {
  // The arguments that are not flags, in order (argv[0] excluded).
  std::vector<std::string> positional;
  // The flags given on the command line, by name ("--noquiet" counts as
  // "quiet").
  std::set<std::string> given;
};

// Parses argv into the binary's absl flags. Flags and positional arguments
// may be mixed; "--" ends the flags. Forms: --name=value, --name value,
// --bool, --nobool (one leading dash works too).
//  --version    prints VersionLine(binary) on stdout and exits 0.
//  --help, -h   prints `usage`, the binary's flags and kExitCodesHelp on
//               stdout and exits 0.
//  an unknown flag, a flag without its value or a bad value: one line
//  "<binary>: <what> (see --help)" on stderr, exit 2.
ParsedCommandLine ParseCommandLineOrExit(absl::string_view binary, absl::string_view usage,
                                         int argc, char** argv);

// Prints "<binary>: <message> (see --help)" on stderr; returns kExitUsage.
int UsageError(absl::string_view binary, absl::string_view message);

}  // namespace shipctl

#endif  // SHIPCTL_COMMON_COMMAND_LINE_H_
