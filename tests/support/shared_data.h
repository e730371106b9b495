#pragma once
// The real data of ../shared/data (or $PIROUETTE_DATA): tests that need it skip, saying so,
// when it is absent.
#include <cstdlib>
#include <filesystem>

#include <gtest/gtest.h>

namespace pirouette::testing {

inline std::filesystem::path sharedDataDir() {
  if (const char* dir = std::getenv("PIROUETTE_DATA"); dir && *dir) return dir;
  return std::filesystem::path(PIROUETTE_SOURCE_DIR) / ".." / "shared" / "data";
}

// The folder of the test's own small files (tests/data).
inline std::filesystem::path testDataDir() { return std::filesystem::path(PIROUETTE_SOURCE_DIR) / "tests" / "data"; }

}  // namespace pirouette::testing

// Skips the test unless `path` (under the shared data folder) exists.
#define PIROUETTE_REQUIRE_SHARED_DATA(path)                                                        \
  do {                                                                                             \
    if (!std::filesystem::exists(path)) {                                                          \
      GTEST_SKIP() << "real data not found at " << (path)                                          \
                   << " (put ../shared/data beside the checkout or set PIROUETTE_DATA)";           \
    }                                                                                              \
  } while (0)
