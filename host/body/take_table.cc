#include "body/take_table.h"

#include <algorithm>
#include <sstream>
#include <vector>

#include <fmt/format.h>

#include "core/error.h"
#include "core/text_lines.h"

namespace pirouette::body {
namespace {

std::vector<std::string> csvFields(const std::string& line) {
  std::vector<std::string> fields;
  std::string field;
  for (std::stringstream row(line); std::getline(row, field, ',');) {
    if (!field.empty() && field.back() == '\r') field.pop_back();
    fields.push_back(field);
  }
  return fields;
}

}  // namespace

TakeTable TakeTable::read(const std::filesystem::path& path) {
  const std::string name = path.string();
  std::stringstream text(readTextFile(path));
  std::string line;
  std::getline(text, line);
  const std::vector<std::string> header = csvFields(line);
  auto column = [&](const std::string& wanted) {
    const auto at = std::find(header.begin(), header.end(), wanted);
    if (at == header.end()) throw fileError(name, 1, fmt::format("no '{}' column", wanted));
    return static_cast<std::size_t>(at - header.begin());
  };
  const std::size_t file = column("file"), fps = column("recorded_fps"), first = column("first_usable_frame");
  TakeTable table;
  for (int number = 2; std::getline(text, line); ++number) {
    const std::vector<std::string> fields = csvFields(line);
    if (fields.size() <= std::max({file, fps, first})) throw fileError(name, number, "too few columns");
    try {
      std::size_t used_fps = 0, used_first = 0;
      const double rate = std::stod(fields[fps], &used_fps);
      const int start = std::stoi(fields[first], &used_first);
      if (used_fps != fields[fps].size() || used_first != fields[first].size() || !(rate > 0 && rate <= 10000) || start < 0)
        throw std::invalid_argument("range");
      table.takes_[std::filesystem::path(fields[file]).stem().string()] = {rate, start};
    } catch (const std::exception&) {
      throw fileError(name, number, "recorded_fps must be a positive number and first_usable_frame a whole number ≥ 0");
    }
  }
  return table;
}

std::optional<std::filesystem::path> TakeTable::discover(const std::filesystem::path& bvh) {
  const std::filesystem::path folder = std::filesystem::absolute(bvh).parent_path();
  for (const std::filesystem::path& candidate : {folder / "manifest.csv", folder.parent_path() / "manifest.csv"}) {
    std::error_code error;
    if (!std::filesystem::is_regular_file(candidate, error)) continue;
    try {
      if (read(candidate).find(bvh)) return candidate;
    } catch (const Error&) {
      // Not a take table (some other manifest.csv): not ours to complain about.
    }
  }
  return std::nullopt;
}

std::optional<TakeTable::Entry> TakeTable::find(const std::filesystem::path& bvh) const {
  const auto found = takes_.find(bvh.stem().string());
  if (found == takes_.end()) return std::nullopt;
  return found->second;
}

}  // namespace pirouette::body
