#pragma once
// Pose2Sim's reference keypoints (reference_3d/*.trc of the Pose2Sim demo): the sequence tests
// project them into the cameras, the carve tests measure the hull against them.
#include <algorithm>
#include <filesystem>
#include <map>
#include <sstream>
#include <string>
#include <vector>

#include <gtest/gtest.h>
#include <opencv2/core/types.hpp>

#include "core/text_lines.h"

namespace pirouette::testing {

// The keypoints of one frame of a TRC file (tab-separated; Y up, in the units its header
// gives), in the lab's world frame (Z up, m) by the README's mapping X, Y, Z = Z, X, Y. Video
// frame k is the TRC's Frame# k + 1.
inline std::map<std::string, cv::Point3d> trcKeypoints(const std::filesystem::path& path, int trc_frame) {
  std::istringstream in(readTextFile(path));
  std::vector<std::vector<std::string>> rows;
  for (std::string line; std::getline(in, line);) {
    if (!line.empty() && line.back() == '\r') line.pop_back();
    std::vector<std::string> fields;
    std::istringstream split(line);
    for (std::string field; std::getline(split, field, '\t');) fields.push_back(field);
    rows.push_back(fields);
  }
  EXPECT_GE(rows.size(), 6u);
  if (rows.size() < 6) return {};
  const auto units_column = std::find(rows[1].begin(), rows[1].end(), "Units") - rows[1].begin();
  const double to_metres = rows[2].at(units_column) == "mm" ? 1e-3 : 1.0;
  EXPECT_TRUE(rows[2].at(units_column) == "m" || rows[2].at(units_column) == "mm") << rows[2].at(units_column);
  std::map<std::string, cv::Point3d> keypoints;
  for (const auto& row : rows) {
    if (row.empty() || row[0] != std::to_string(trc_frame)) continue;
    for (std::size_t column = 2; column + 2 < row.size(); column += 3) {
      const std::string& name = rows[3].at(column);
      const double x = std::stod(row[column]), y = std::stod(row[column + 1]), z = std::stod(row[column + 2]);
      keypoints[name] = cv::Point3d(z, x, y) * to_metres;
    }
  }
  return keypoints;
}

}  // namespace pirouette::testing
