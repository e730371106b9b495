#pragma once
// Seeds for tests on fresh random inputs: a new seed every run (so inputs are not fixtures),
// printed on failure, and fixed with PIROUETTE_TEST_SEED=<n> to replay a failing run.
#include <cstdint>
#include <cstdlib>
#include <random>
#include <string>

#include <gtest/gtest.h>

namespace pirouette::testing {

inline std::uint64_t testSeed() {
  if (const char* fixed = std::getenv("PIROUETTE_TEST_SEED")) return std::stoull(fixed);
  return (std::uint64_t{std::random_device{}()} << 32) | std::random_device{}();
}

// Declares `seed` and attaches "PIROUETTE_TEST_SEED=<seed>" to every failure in scope.
#define PIROUETTE_FRESH_SEED(seed)            \
  const std::uint64_t seed = ::pirouette::testing::testSeed(); \
  SCOPED_TRACE("PIROUETTE_TEST_SEED=" + std::to_string(seed))

}  // namespace pirouette::testing
