#pragma once
// A table of takes (the shared mocap manifest.csv): per BVH its real frame rate and first
// usable frame, because BVH headers are not always right about the rate (some CMU files say
// 120 fps for 60 fps recordings).
#include <filesystem>
#include <map>
#include <optional>
#include <string>

namespace pirouette::body {

class TakeTable {
 public:
  struct Entry {
    std::optional<double> fps;
    std::optional<int> first_frame;
  };

  // CSV with at least the columns file, recorded_fps, first_usable_frame; throws Error
  // "path:line: what is wrong" on malformed rows.
  static TakeTable read(const std::filesystem::path& path);
  // The manifest.csv beside a BVH or in its parent folder that lists it, if there is one.
  static std::optional<std::filesystem::path> discover(const std::filesystem::path& bvh);

  // The take's row by file stem ("60_12"), if listed.
  std::optional<Entry> find(const std::filesystem::path& bvh) const;
  bool empty() const { return takes_.empty(); }

 private:
  std::map<std::string, Entry> takes_;
};

}  // namespace pirouette::body
