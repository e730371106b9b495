#pragma once
// Seeded random mutation of text inputs for parser robustness tests (clang's libFuzzer is not
// in the default toolchain): byte flips, deletions, insertions of format tokens, truncations
// and duplicated spans.
#include <random>
#include <string>
#include <vector>

namespace pirouette::testing {

inline std::string mutate(std::string text, const std::vector<std::string>& tokens, std::mt19937_64& rng) {
  const int edits = 1 + static_cast<int>(rng() % 4);
  for (int e = 0; e < edits && !text.empty(); ++e) {
    const std::size_t at = rng() % text.size();
    switch (rng() % 5) {
      case 0: text[at] = static_cast<char>(rng() % 256); break;
      case 1: text.erase(at, 1 + rng() % 16); break;
      case 2: text.insert(at, tokens[rng() % tokens.size()]); break;
      case 3: text.resize(at); break;
      case 4: text.insert(at, text.substr(rng() % text.size(), rng() % 64)); break;
    }
  }
  return text;
}

}  // namespace pirouette::testing
