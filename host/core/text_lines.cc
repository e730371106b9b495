#include "core/text_lines.h"

#include <charconv>
#include <cmath>
#include <fstream>
#include <sstream>

#include <fmt/format.h>

#include "core/error.h"

namespace pirouette {

std::string readTextFile(const std::filesystem::path& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw Error(fmt::format("{}: cannot open", path.string()));
  std::stringstream text;
  text << in.rdbuf();
  return text.str();
}

TextLines::TextLines(std::string_view text, std::string source_name) : text_(text), source_(std::move(source_name)) {
  std::string_view rest = text_;
  int number = 0;
  while (!rest.empty()) {
    const std::size_t end = rest.find('\n');
    std::string_view line = rest.substr(0, end);
    rest = end == std::string_view::npos ? std::string_view() : rest.substr(end + 1);
    ++number;
    if (const std::size_t hash = line.find('#'); hash != std::string_view::npos) line = line.substr(0, hash);
    TextLine parsed{number, {}};
    std::size_t pos = 0;
    auto is_space = [](char c) { return c == ' ' || c == '\t' || c == '\r'; };
    while (pos < line.size()) {
      while (pos < line.size() && is_space(line[pos])) ++pos;
      const std::size_t start = pos;
      while (pos < line.size() && !is_space(line[pos])) ++pos;
      if (pos > start) parsed.fields.push_back(line.substr(start, pos - start));
    }
    if (!parsed.fields.empty()) lines_.push_back(std::move(parsed));
  }
}

int TextLines::expectHeader(std::string_view magic, int oldest, int newest) const {
  if (lines_.empty() || lines_.front().fields.front() != magic) {
    throw fileError(source_, lines_.empty() ? 1 : lines_.front().number,
                    fmt::format("not a {} file (the first line must be '{} {}')", magic, magic, newest));
  }
  const TextLine& header = lines_.front();
  expectFieldCount(header, 2);
  const double version = number(header, 1);
  if (version < oldest || version > newest || version != std::floor(version)) {
    const std::string expected = oldest == newest ? std::to_string(newest) : fmt::format("{} to {}", oldest, newest);
    fail(header, fmt::format("{} version {} is not supported (expected {})", magic, header.fields[1], expected));
  }
  return static_cast<int>(version);
}

void TextLines::fail(const TextLine& line, const std::string& what) const { throw fileError(source_, line.number, what); }

void TextLines::expectFieldCount(const TextLine& line, std::size_t count) const {
  if (line.fields.size() != count) {
    fail(line, fmt::format("'{}' takes {} fields, found {}", line.fields.front(), count - 1, line.fields.size() - 1));
  }
}

double TextLines::number(const TextLine& line, std::size_t field) const {
  const std::string_view token = line.fields.at(field);
  double value = 0.0;
  const auto [end, error] = std::from_chars(token.data(), token.data() + token.size(), value);
  if (error != std::errc() || end != token.data() + token.size() || !std::isfinite(value)) {
    fail(line, fmt::format("expected a number, found '{}'", token));
  }
  return value;
}

}  // namespace pirouette
