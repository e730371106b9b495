#pragma once
// "--frames A:B" for the commands that take a range of frames.
#include <string>
#include <utility>

namespace pirouette::app {

// "A:B" → frames A..B−1 of `frames`; "A:" → from A to the end; "" → all. Throws Error.
std::pair<int, int> frameRange(const std::string& text, int frames);

}  // namespace pirouette::app
