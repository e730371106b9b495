#pragma once
// The one place that compares a compute path with its CPU reference (the ncnn habit): every
// pass's parity test runs the reference first, then the other backend on the same inputs,
// and checks every output with a tolerance stated next to the test. VulkanTest gives each
// test a Context with the Khronos validation layer on; any validation error fails the test.
#include <cmath>
#include <memory>
#include <span>
#include <string>

#include <fmt/format.h>
#include <gtest/gtest.h>

#include "gpu/context.h"

namespace pirouette::testing {

// |actual − reference| ≤ absolute + relative·|reference|, elementwise.
struct Tolerance {
  double absolute = 0.0;
  double relative = 0.0;
};

template <typename T, typename U>
::testing::AssertionResult matchesReference(std::span<const T> reference, std::span<const U> actual, Tolerance tol) {
  if (reference.size() != actual.size()) {
    return ::testing::AssertionFailure() << "sizes differ: reference " << reference.size() << ", actual "
                                         << actual.size();
  }
  std::size_t failures = 0, first = 0;
  double worst_excess = 0.0;
  for (std::size_t i = 0; i < reference.size(); ++i) {
    const double r = static_cast<double>(reference[i]);
    const double a = static_cast<double>(actual[i]);
    const double allowed = tol.absolute + tol.relative * std::abs(r);
    const double error = std::abs(a - r);
    if (!(error <= allowed)) {  // also catches NaN
      if (failures++ == 0) first = i;
      worst_excess = std::max(worst_excess, error / allowed);
    }
  }
  if (failures == 0) return ::testing::AssertionSuccess();
  return ::testing::AssertionFailure() << fmt::format(
             "{} of {} outputs outside tolerance (abs {:g} + rel {:g}); first at [{}]: reference {:.9g}, actual "
             "{:.9g}; worst error {:.3g}x the allowed",
             failures, reference.size(), tol.absolute, tol.relative, first, static_cast<double>(reference[first]),
             static_cast<double>(actual[first]), worst_excess);
}

// Two lists of keyed results sorted by key (voxels by cell): keys found in only one list may
// be at most `max_unmatched` × the reference's size (classification ties), and the values of
// the keys in both must pass `same`.
template <typename T, typename Key, typename Same>
::testing::AssertionResult matchesReferenceSet(std::span<const T> reference, std::span<const T> actual, Key key, Same same,
                                               double max_unmatched) {
  std::size_t i = 0, j = 0, unmatched = 0, mismatched = 0;
  while (i < reference.size() || j < actual.size()) {
    if (j == actual.size() || (i < reference.size() && key(reference[i]) < key(actual[j]))) {
      ++unmatched, ++i;
    } else if (i == reference.size() || key(actual[j]) < key(reference[i])) {
      ++unmatched, ++j;
    } else {
      mismatched += !same(reference[i], actual[j]);
      ++i, ++j;
    }
  }
  const double allowed = max_unmatched * static_cast<double>(reference.size());
  if (static_cast<double>(unmatched) <= allowed && mismatched == 0) return ::testing::AssertionSuccess();
  return ::testing::AssertionFailure() << fmt::format(
             "reference {} items, actual {}: {} keys in only one of them (allowed {:.1f}), {} common keys with different values",
             reference.size(), actual.size(), unmatched, allowed, mismatched);
}

class VulkanTest : public ::testing::Test {
 protected:
  void SetUp() override {
    gpu::ContextOptions options;
    options.validation = true;
    try {
      context_ = std::make_shared<gpu::Context>(options);
    } catch (const gpu::Unavailable& e) {
      FAIL() << "no Vulkan device for a Vulkan test (" << e.what()
             << "); `make test` installs Mesa lavapipe, which needs no GPU";
    }
  }
  void TearDown() override {
    if (!context_) return;
    const auto messages = context_->takeValidationMessages();
    for (const auto& message : messages) ADD_FAILURE() << "Vulkan validation error: " << message;
  }
  gpu::Context& context() { return *context_; }
  std::shared_ptr<gpu::Context> sharedContext() { return context_; }

 private:
  std::shared_ptr<gpu::Context> context_;
};

}  // namespace pirouette::testing
