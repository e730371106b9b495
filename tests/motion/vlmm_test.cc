#include "motion/vlmm.h"

#include <algorithm>
#include <map>

#include <gtest/gtest.h>

#include "core/error.h"
#include "core/random.h"
#include "support/test_seed.h"

namespace pirouette::motion {
namespace {

// A source over {0, 1, 2} whose memory varies: after 1 the next symbol depends on the symbol
// before it (0 1 → 2, 2 1 → 0, 1 1 → anything), after 0 or 2 only the last symbol matters.
std::vector<double> sourceDistribution(int before, int last) {
  if (last == 1) {
    if (before == 0) return {0.05, 0.05, 0.9};
    if (before == 2) return {0.9, 0.05, 0.05};
    return {1.0 / 3, 1.0 / 3, 1.0 / 3};
  }
  return last == 0 ? std::vector<double>{0.1, 0.8, 0.1} : std::vector<double>{0.3, 0.6, 0.1};
}

int draw(const std::vector<double>& p, Rng& rng) {
  double u = rng.uniform();
  int s = 0;
  while (s + 1 < static_cast<int>(p.size()) && u >= p[s]) u -= p[s++];
  return s;
}

std::vector<int> sampleSource(int length, Rng& rng) {
  std::vector<int> out = {0, 1};
  while (static_cast<int>(out.size()) < length) out.push_back(draw(sourceDistribution(out[out.size() - 2], out.back()), rng));
  return out;
}

// The source's true entropy rate (bits/symbol), from its stationary pair distribution.
double sourceEntropyRate() {
  std::vector<double> pair(9, 1.0 / 9);
  for (int it = 0; it < 2000; ++it) {
    std::vector<double> next(9, 0.0);
    for (int a = 0; a < 3; ++a)
      for (int b = 0; b < 3; ++b) {
        const auto p = sourceDistribution(a, b);
        for (int c = 0; c < 3; ++c) next[3 * b + c] += pair[3 * a + b] * p[c];
      }
    pair = next;
  }
  double h = 0.0;
  for (int a = 0; a < 3; ++a)
    for (int b = 0; b < 3; ++b)
      for (const double p : sourceDistribution(a, b)) h -= pair[3 * a + b] * p * std::log2(p);
  return h;
}

int stateOf(const Vlmm& vlmm, const std::vector<int>& context) {
  for (int q = 0; q < vlmm.stateCount(); ++q) {
    if (vlmm.context(q) == context) return q;
  }
  return -1;
}

VlmmOptions testOptions() {
  VlmmOptions options;
  options.max_memory = 4;
  options.ratio = 1.2;
  // Sampling noise must not grow the tree: ~300 candidate contexts are tested, so each test is
  // at 1e-6 (z = 4.75) for a false context in well under 1 % of runs; the true contexts' G
  // statistics are in the thousands.
  options.significance_z = 4.75;
  return options;
}

TEST(Vlmm, RecoversTheSourcesVariableLengthContexts) {
  PIROUETTE_FRESH_SEED(seed);
  Rng rng(seed);
  const Vlmm vlmm = Vlmm::learn({sampleSource(60000, rng)}, 3, testOptions());
  const int after01 = stateOf(vlmm, {0, 1}), after21 = stateOf(vlmm, {2, 1});
  ASSERT_GE(after01, 0);
  ASSERT_GE(after21, 0);
  EXPECT_NEAR(vlmm.probability(after01, 2), 0.9, 0.02);
  EXPECT_NEAR(vlmm.probability(after21, 0), 0.9, 0.02);
  // Nothing longer than 2 carries information here, so the tree stays shallow.
  for (int q = 0; q < vlmm.stateCount(); ++q) EXPECT_LE(vlmm.context(q).size(), 3u) << q;

  const std::vector<int> heldout = sampleSource(20000, rng);
  const double h = sourceEntropyRate();
  EXPECT_NEAR(vlmm.logLoss(heldout), h, 0.03);
  VlmmOptions markov = testOptions();
  markov.max_memory = 1;
  const Vlmm first_order = Vlmm::learn({sampleSource(60000, rng)}, 3, markov);
  EXPECT_GT(first_order.logLoss(heldout), vlmm.logLoss(heldout) + 0.1);
}

TEST(Vlmm, TransitionsTrackTheLongestStateSuffix) {
  Rng rng(2);
  const Vlmm vlmm = Vlmm::learn({sampleSource(30000, rng)}, 3, testOptions());
  for (int q = 0; q < vlmm.stateCount(); ++q) {
    for (int a = 0; a < 3; ++a) {
      std::vector<int> extended = vlmm.context(q);
      extended.push_back(a);
      if (static_cast<int>(extended.size()) > vlmm.maxMemory()) extended.erase(extended.begin());
      const std::vector<int>& target = vlmm.context(vlmm.next(q, a));
      ASSERT_LE(target.size(), extended.size());
      EXPECT_TRUE(std::equal(target.rbegin(), target.rend(), extended.rbegin())) << "not a suffix";
      // No longer suffix of the extended context is a state.
      for (std::size_t length = target.size() + 1; length <= extended.size(); ++length) {
        EXPECT_LT(stateOf(vlmm, std::vector<int>(extended.end() - static_cast<long>(length), extended.end())), 0);
      }
    }
  }
}

TEST(Vlmm, SamplesReproduceTheSourcesNgramStatistics) {
  PIROUETTE_FRESH_SEED(seed);
  Rng rng(seed);
  const Vlmm vlmm = Vlmm::learn({sampleSource(80000, rng)}, 3, testOptions());
  const std::vector<int> generated = vlmm.sample(80000, rng);
  const std::vector<int> source = sampleSource(80000, rng);
  for (int n = 1; n <= 3; ++n) {
    std::map<std::vector<int>, double> a, b;
    for (std::size_t t = 0; t + n <= source.size(); ++t) {
      a[std::vector<int>(source.begin() + t, source.begin() + t + n)] += 1.0 / source.size();
      b[std::vector<int>(generated.begin() + t, generated.begin() + t + n)] += 1.0 / generated.size();
    }
    for (const auto& [gram, p] : a) EXPECT_NEAR(b[gram], p, 0.01) << n << "-gram";
  }
}

TEST(Vlmm, RejectsInconsistentTables) {
  EXPECT_THROW(Vlmm(2, 1, {{}}, {{0.5, 0.6}}, {{0, 0}}), Error);        // does not sum to 1
  EXPECT_THROW(Vlmm(2, 1, {{}}, {{0.5, 0.5}}, {{0, 3}}), Error);        // no state 3
  EXPECT_THROW(Vlmm(2, 1, {{1}}, {{0.5, 0.5}}, {{0, 0}}), Error);       // state 0 not empty
  EXPECT_THROW(Vlmm::learn({{0, 5}}, 2, VlmmOptions{}), Error);         // symbol out of range
  EXPECT_NO_THROW(Vlmm(2, 1, {{}}, {{0.5, 0.5}}, {{0, 0}}));
}

}  // namespace
}  // namespace pirouette::motion
