#include "app/frame_range.h"

#include <algorithm>
#include <stdexcept>

#include <fmt/format.h>

#include "core/error.h"

namespace pirouette::app {

std::pair<int, int> frameRange(const std::string& text, int frames) {
  if (text.empty()) return {0, frames};
  const auto colon = text.find(':');
  try {
    if (colon == std::string::npos) throw std::invalid_argument("no colon");
    const int first = std::stoi(text.substr(0, colon));
    const int end = colon + 1 == text.size() ? frames : std::stoi(text.substr(colon + 1));
    if (first < 0 || end <= first) throw std::invalid_argument("empty");
    if (first >= frames) throw Error(fmt::format("--frames {}: there are {} frames", text, frames));
    return {first, std::min(end, frames)};
  } catch (const std::invalid_argument&) {
    throw Error(fmt::format("--frames {}: expected A:B with 0 ≤ A < B (or A:)", text));
  } catch (const std::out_of_range&) {
    throw Error(fmt::format("--frames {}: expected A:B with 0 ≤ A < B (or A:)", text));
  }
}

}  // namespace pirouette::app
