// shipctl_config_reference [FILE]: writes the Markdown reference of the
// controller configuration (docs/configuration.md) to FILE, or to stdout.
#include <cstdio>
#include <fstream>
#include <iostream>
#include <string>

#include "config/parameters.h"

int main(int argc, char** argv) {
  const std::string doc = shipctl::ConfigurationReferenceMarkdown();
  if (argc < 2) {
    std::cout << doc;
    return std::cout.good() ? 0 : 1;
  }
  std::ofstream out(argv[1], std::ios::binary | std::ios::trunc);
  out << doc;
  out.close();
  if (!out) {
    std::fprintf(stderr, "cannot write %s\n", argv[1]);
    return 1;
  }
  return 0;
}
