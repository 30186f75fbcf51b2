#include "common/command_line.h"

#include <algorithm>
#include <cstdio>
#include <cstdlib>
#include <iostream>
#include <optional>

#include "absl/flags/parse.h"
#include "absl/flags/reflection.h"
#include "absl/flags/usage.h"
#include "absl/flags/usage_config.h"
#include "absl/strings/match.h"
#include "absl/strings/str_cat.h"
#include "common/version.h"

namespace shipctl {
namespace {

// absl's own flags (--flagfile, --helpfull, ...) are left to absl.
bool IsAbslFlag(const absl::CommandLineFlag& flag) {
  return absl::StrContains(flag.Filename(), "absl/");
}

void PrintHelp(absl::string_view usage) {
  std::cout << usage << "\nflags:\n";
  std::vector<const absl::CommandLineFlag*> flags;
  for (const auto& [name, flag] : absl::GetAllFlags()) {
    if (!IsAbslFlag(*flag)) flags.push_back(flag);
  }
  std::sort(flags.begin(), flags.end(),
            [](const auto* a, const auto* b) { return a->Name() < b->Name(); });
  for (const absl::CommandLineFlag* flag : flags) {
    std::cout << "  --" << flag->Name() << " (default '" << flag->DefaultValue()
              << "'): " << flag->Help() << "\n";
  }
  std::cout << "  --help: this text; --version: the version\n" << kExitCodesHelp << "\n";
}

// Checks argv against the registered flags the way absl::ParseCommandLine
// reads it, so that every mistake is found before absl (which would exit 1)
// sees it. Returns the first mistake, if any.
std::optional<std::string> Check(int argc, char** argv, ParsedCommandLine* out, bool* help,
                                 bool* version) {
  for (int i = 1; i < argc; ++i) {
    absl::string_view arg = argv[i];
    if (arg == "--") {
      for (++i; i < argc; ++i) out->positional.emplace_back(argv[i]);
      break;
    }
    if (!absl::StartsWith(arg, "-") || arg == "-") {
      out->positional.emplace_back(arg);
      continue;
    }
    arg.remove_prefix(absl::StartsWith(arg, "--") ? 2 : 1);
    const size_t eq = arg.find('=');
    const bool has_value = eq != absl::string_view::npos;
    std::string name(arg.substr(0, eq));
    std::string value(has_value ? arg.substr(eq + 1) : "");
    if (name == "help" || name == "h") {
      *help = true;
      continue;
    }
    if (name == "version") {
      *version = true;
      continue;
    }
    absl::CommandLineFlag* flag = absl::FindCommandLineFlag(name);
    if (flag == nullptr && absl::StartsWith(name, "no")) {
      absl::CommandLineFlag* negated = absl::FindCommandLineFlag(name.substr(2));
      if (negated != nullptr && negated->IsOfType<bool>() && !has_value) {
        out->given.insert(name.substr(2));
        continue;
      }
    }
    if (flag == nullptr) return absl::StrCat("unknown flag --", name);
    if (!has_value) {
      if (flag->IsOfType<bool>()) {
        value = "true";
      } else if (i + 1 < argc) {
        value = argv[++i];
      } else {
        return absl::StrCat("flag --", name, " needs a value");
      }
    }
    if (!IsAbslFlag(*flag)) {
      // absl parses it again, to the same value.
      std::string error;
      if (!flag->ParseFrom(value, &error)) {
        return absl::StrCat("bad value '", value, "' for --", name, ": ", error);
      }
    }
    out->given.insert(name);
  }
  return std::nullopt;
}

}  // namespace

int UsageError(absl::string_view binary, absl::string_view message) {
  std::cerr << binary << ": " << message << " (see --help)\n";
  return kExitUsage;
}

ParsedCommandLine ParseCommandLineOrExit(absl::string_view binary, absl::string_view usage,
                                         int argc, char** argv) {
  // absl allows one usage message per process (for its --helpfull).
  static const bool usage_set = [&] {
    absl::SetProgramUsageMessage(usage);
    return true;
  }();
  (void)usage_set;
  absl::FlagsUsageConfig config;
  const std::string version_line = VersionLine(binary) + "\n";
  config.version_string = [version_line] { return version_line; };
  absl::SetFlagsUsageConfig(config);

  ParsedCommandLine parsed;
  bool help = false, version = false;
  if (std::optional<std::string> error = Check(argc, argv, &parsed, &help, &version)) {
    std::exit(UsageError(binary, *error));
  }
  if (version) {
    std::cout << version_line << std::flush;
    std::exit(kExitOk);
  }
  if (help) {
    PrintHelp(usage);
    std::cout << std::flush;
    std::exit(kExitOk);
  }
  // Sets the flags (and handles absl's own, e.g. --flagfile).
  absl::ParseCommandLine(argc, argv);
  return parsed;
}

}  // namespace shipctl
