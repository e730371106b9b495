#pragma once
// Line-oriented text files (models, skeleton maps): whitespace-separated fields, '#' starts a
// comment, blank lines ignored, and every error names the file and line.
#include <filesystem>
#include <string>
#include <string_view>
#include <vector>

#include <Eigen/Core>

namespace pirouette {

// The whole file as bytes; throws Error "path: cannot open" when it cannot be read.
std::string readTextFile(const std::filesystem::path& path);

struct TextLine {
  int number = 0;  // 1-based
  std::vector<std::string_view> fields;
};

class TextLines {
 public:
  TextLines(std::string_view text, std::string source_name);

  const std::vector<TextLine>& lines() const { return lines_; }
  const std::string& source() const { return source_; }

  // The first line must be "<magic> <version>" with a version this reader knows.
  void expectHeader(std::string_view magic, int version) const { expectHeader(magic, version, version); }
  // … with a version from `oldest` to `newest`, which it returns (readers of older formats).
  int expectHeader(std::string_view magic, int oldest, int newest) const;

  // Field parsers that throw "file:line: what" errors.
  [[noreturn]] void fail(const TextLine& line, const std::string& what) const;
  void expectFieldCount(const TextLine& line, std::size_t count) const;
  double number(const TextLine& line, std::size_t field) const;
  // Fields first, first + 1, first + 2 as a vector.
  Eigen::Vector3d vector3(const TextLine& line, std::size_t first) const {
    return {number(line, first), number(line, first + 1), number(line, first + 2)};
  }

 private:
  std::string text_;
  std::string source_;
  std::vector<TextLine> lines_;
};

}  // namespace pirouette
