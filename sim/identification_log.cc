#include "sim/identification_log.h"

#include <map>

#include "absl/strings/ascii.h"
#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_join.h"
#include "absl/strings/str_split.h"

namespace shipctl::sim {

absl::StatusOr<std::vector<control::IdentificationSample>> ParseIdentificationCsv(
    absl::string_view text) {
  std::vector<absl::string_view> lines = absl::StrSplit(text, '\n');
  size_t line = 0;
  auto cells_of = [](absl::string_view l) {
    std::vector<absl::string_view> cells = absl::StrSplit(absl::StripSuffix(l, "\r"), ',');
    for (absl::string_view& c : cells) c = absl::StripAsciiWhitespace(c);
    return cells;
  };
  while (line < lines.size() && absl::StripAsciiWhitespace(lines[line]).empty()) ++line;
  if (line == lines.size()) return absl::InvalidArgumentError("the log is empty (no header row)");
  const std::vector<absl::string_view> header = cells_of(lines[line]);
  std::map<std::string, int> where;
  for (size_t i = 0; i < header.size(); ++i) where.emplace(std::string(header[i]), i);
  int column[6];
  std::vector<std::string> missing;
  for (int c = 0; c < 6; ++c) {
    auto it = where.find(kIdentificationColumns[c]);
    if (it == where.end()) {
      missing.push_back(kIdentificationColumns[c]);
    } else {
      column[c] = it->second;
    }
  }
  if (!missing.empty()) {
    return absl::InvalidArgumentError(
        absl::StrCat("line ", line + 1, ": the header has no column ", absl::StrJoin(missing, ", "),
                     " (needs t_s, x_m, y_m, psi_rad, surge_n, yaw_nm)"));
  }
  std::vector<control::IdentificationSample> samples;
  for (++line; line < lines.size(); ++line) {
    if (absl::StripAsciiWhitespace(lines[line]).empty()) continue;
    const std::vector<absl::string_view> cells = cells_of(lines[line]);
    if (cells.size() != header.size()) {
      return absl::InvalidArgumentError(absl::StrCat("line ", line + 1, ": ", cells.size(),
                                                     " cells, the header has ", header.size()));
    }
    double v[6];
    int empty_pose = 0;
    for (int c = 0; c < 6; ++c) {
      const absl::string_view cell = cells[column[c]];
      const bool pose = c >= 1 && c <= 3;
      if (pose && cell.empty()) {
        ++empty_pose;
        v[c] = 0;
        continue;
      }
      if (!absl::SimpleAtod(cell, &v[c])) {
        return absl::InvalidArgumentError(absl::StrCat("line ", line + 1, ": column ",
                                                       kIdentificationColumns[c], ": '", cell,
                                                       "' is not a number"));
      }
    }
    if (empty_pose != 0 && empty_pose != 3) {
      return absl::InvalidArgumentError(absl::StrCat(
          "line ", line + 1, ": x_m, y_m, psi_rad must be all given or all empty (missing pose)"));
    }
    control::IdentificationSample s;
    s.t = v[0];
    s.pose = control::Vector3d(v[1], v[2], v[3]);
    s.pose_valid = empty_pose == 0;
    s.tau = control::Vector2d(v[4], v[5]);
    samples.push_back(s);
  }
  if (samples.empty()) return absl::InvalidArgumentError("the log has no data rows");
  return samples;
}

}  // namespace shipctl::sim
