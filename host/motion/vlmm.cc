#include "motion/vlmm.h"

#include <algorithm>
#include <cmath>
#include <deque>
#include <map>
#include <numeric>
#include <set>

#include <fmt/format.h>

#include "core/error.h"

namespace pirouette::motion {
namespace {

using Context = std::vector<int>;  // oldest symbol first

Context suffixOf(const Context& s) { return Context(s.begin() + 1, s.end()); }  // drops the oldest
Context prefixOf(const Context& s) { return Context(s.begin(), s.end() - 1); }  // drops the newest

// Next-symbol counts after every context of length ≤ N.
class ContextCounts {
 public:
  ContextCounts(const std::vector<std::vector<int>>& sequences, int alphabet, int max_memory) : alphabet_(alphabet) {
    for (const auto& sequence : sequences) {
      for (std::size_t t = 0; t < sequence.size(); ++t) {
        for (int length = 0; length <= max_memory && length <= static_cast<int>(t); ++length) {
          const Context context(sequence.begin() + static_cast<long>(t) - length, sequence.begin() + static_cast<long>(t));
          auto& counts = counts_[context];
          if (counts.empty()) counts.assign(alphabet, 0.0);
          counts[sequence[t]] += 1.0;
        }
        ++positions_;
      }
    }
  }

  double occurrences(const Context& s) const {
    const auto found = counts_.find(s);
    if (found == counts_.end()) return 0.0;
    double total = 0.0;
    for (const double c : found->second) total += c;
    return total;
  }
  double probability(const Context& s) const { return positions_ > 0 ? occurrences(s) / positions_ : 0.0; }
  std::vector<double> raw(const Context& s) const {
    const auto found = counts_.find(s);
    return found == counts_.end() ? std::vector<double>(alphabet_, 0.0) : found->second;
  }
  std::vector<double> conditional(const Context& s) const {
    const auto found = counts_.find(s);
    const double total = occurrences(s);
    std::vector<double> p(alphabet_, 1.0 / alphabet_);
    if (found == counts_.end() || total == 0.0) return p;
    for (int a = 0; a < alphabet_; ++a) p[a] = found->second[a] / total;
    return p;
  }

 private:
  int alphabet_;
  double positions_ = 0.0;
  std::map<Context, std::vector<double>> counts_;
};

// Wilson–Hilferty: the chi-squared quantile at z standard deviations, for df degrees of freedom.
double chiSquaredQuantile(double df, double z) {
  const double a = 2.0 / (9.0 * df);
  return df * std::pow(1.0 - a + z * std::sqrt(a), 3.0);
}

// RST's condition — some symbol predicted with probability ≥ threshold whose probability
// differs from the parent suffix's by a factor ≥ ratio — and, so that sampling noise in rare
// contexts does not grow the tree, a G-test against the parent at the 0.1 % level.
bool significant(const std::vector<double>& counts, const std::vector<double>& parent, double threshold, double ratio,
                 double z) {
  double total = 0.0;
  for (const double c : counts) total += c;
  if (total == 0.0) return false;
  bool differs = false;
  double g = 0.0;
  int observed = 0;
  for (std::size_t a = 0; a < counts.size(); ++a) {
    const double p = counts[a] / total;
    if (counts[a] > 0) {
      ++observed;
      g += 2.0 * counts[a] * std::log(p / std::max(parent[a], 1e-300));
    }
    if (p < threshold) continue;
    if (parent[a] == 0.0 || p / parent[a] >= ratio || p / parent[a] <= 1.0 / ratio) differs = true;
  }
  if (z < 0) return differs;
  return differs && observed > 1 && g >= chiSquaredQuantile(observed - 1, z);
}

void insertWithSuffixes(std::set<Context>& nodes, Context s) {
  while (nodes.insert(s).second && !s.empty()) s = suffixOf(s);
}

// The longest suffix of s (after truncating it to `max_memory`) that is in `nodes`.
Context longestSuffixIn(const std::set<Context>& nodes, Context s, int max_memory) {
  if (static_cast<int>(s.size()) > max_memory) s.erase(s.begin(), s.end() - max_memory);
  while (!nodes.contains(s)) s = suffixOf(s);
  return s;
}

}  // namespace

Vlmm Vlmm::learn(const std::vector<std::vector<int>>& sequences, int alphabet, const VlmmOptions& options) {
  if (alphabet < 1) throw Error("VLMM: the alphabet is empty");
  if (options.max_memory < 0) throw Error("VLMM: max memory must be ≥ 0");
  for (const auto& sequence : sequences) {
    for (const int symbol : sequence) {
      if (symbol < 0 || symbol >= alphabet) throw Error(fmt::format("VLMM: symbol {} outside 0..{}", symbol, alphabet - 1));
    }
  }
  const ContextCounts counts(sequences, alphabet, options.max_memory);
  const double gamma_min = options.smoothing / alphabet;
  const double threshold = (1.0 + options.alpha) * gamma_min;

  // Ron, Singer & Tishby's Learn-PST, breadth first from the length-1 contexts.
  std::set<Context> tree = {Context{}};
  std::deque<Context> candidates;
  for (int a = 0; a < alphabet && options.max_memory > 0; ++a) {
    if (counts.probability({a}) >= options.min_context_probability) candidates.push_back({a});
  }
  while (!candidates.empty()) {
    const Context s = candidates.front();
    candidates.pop_front();
    if (!options.prune || significant(counts.raw(s), counts.conditional(suffixOf(s)), threshold, options.ratio, options.significance_z)) {
      insertWithSuffixes(tree, s);
    }
    if (static_cast<int>(s.size()) < options.max_memory) {
      for (int a = 0; a < alphabet; ++a) {
        Context longer = s;
        longer.insert(longer.begin(), a);
        if (counts.probability(longer) >= options.min_context_probability) candidates.push_back(longer);
      }
    }
  }

  // Close under prefixes so the automaton can track the longest node suffix of the history.
  std::set<Context> states = tree;
  std::deque<Context> pending(tree.begin(), tree.end());
  while (!pending.empty()) {
    const Context s = pending.front();
    pending.pop_front();
    if (s.empty()) continue;
    Context p = prefixOf(s);
    while (states.insert(p).second) {
      pending.push_back(p);
      if (p.empty()) break;
      p = suffixOf(p);
    }
  }

  Vlmm vlmm;
  vlmm.alphabet_ = alphabet;
  vlmm.max_memory_ = options.max_memory;
  // Shorter contexts first, so the empty context is state 0.
  std::vector<Context> ordered(states.begin(), states.end());
  std::stable_sort(ordered.begin(), ordered.end(), [](const Context& a, const Context& b) { return a.size() < b.size(); });
  std::map<Context, int> index;
  for (std::size_t q = 0; q < ordered.size(); ++q) index[ordered[q]] = static_cast<int>(q);
  // Shrunk next-symbol distributions of the PST's own nodes, parents before children.
  std::map<Context, std::vector<double>> shrunk;
  for (const Context& s : ordered) {
    if (!tree.contains(s)) continue;
    const std::vector<double> n = counts.raw(s);
    const double total = std::accumulate(n.begin(), n.end(), 0.0);
    const std::vector<double> parent = s.empty() ? std::vector<double>(alphabet, 1.0 / alphabet) : shrunk.at(suffixOf(s));
    std::vector<double> p(alphabet);
    for (int a = 0; a < alphabet; ++a) p[a] = (n[a] + options.backoff * parent[a]) / (total + options.backoff);
    shrunk[s] = std::move(p);
  }
  for (const Context& s : ordered) {
    const std::vector<double>& p = shrunk.at(longestSuffixIn(tree, s, options.max_memory));
    std::vector<double> gamma(alphabet);
    for (int a = 0; a < alphabet; ++a) gamma[a] = (1.0 - options.smoothing) * p[a] + gamma_min;
    std::vector<int> tau(alphabet);
    for (int a = 0; a < alphabet; ++a) {
      Context extended = s;
      extended.push_back(a);
      tau[a] = index.at(longestSuffixIn(states, extended, options.max_memory));
    }
    vlmm.contexts_.push_back(s);
    vlmm.gamma_.push_back(std::move(gamma));
    vlmm.tau_.push_back(std::move(tau));
  }
  return vlmm;
}

Vlmm::Vlmm(int alphabet, int max_memory, std::vector<std::vector<int>> contexts, std::vector<std::vector<double>> gamma,
           std::vector<std::vector<int>> tau)
    : alphabet_(alphabet), max_memory_(max_memory), contexts_(std::move(contexts)), gamma_(std::move(gamma)),
      tau_(std::move(tau)) {
  check();
}

void Vlmm::check() const {
  if (alphabet_ < 1 || contexts_.empty()) throw Error("VLMM: no states");
  if (gamma_.size() != contexts_.size() || tau_.size() != contexts_.size()) throw Error("VLMM: state tables differ in size");
  if (!contexts_[0].empty()) throw Error("VLMM: state 0 must be the empty context");
  for (std::size_t q = 0; q < contexts_.size(); ++q) {
    if (static_cast<int>(contexts_[q].size()) > max_memory_) throw Error(fmt::format("VLMM: state {} is longer than the memory", q));
    if (static_cast<int>(gamma_[q].size()) != alphabet_ || static_cast<int>(tau_[q].size()) != alphabet_) {
      throw Error(fmt::format("VLMM: state {} does not cover the alphabet", q));
    }
    double total = 0.0;
    for (const double p : gamma_[q]) {
      if (!(p > 0.0 && p <= 1.0)) throw Error(fmt::format("VLMM: state {} has a probability outside (0, 1]", q));
      total += p;
    }
    if (std::abs(total - 1.0) > 1e-6) throw Error(fmt::format("VLMM: state {}'s probabilities sum to {}", q, total));
    for (const int next : tau_[q]) {
      if (next < 0 || next >= stateCount()) throw Error(fmt::format("VLMM: state {} moves to a state that does not exist", q));
    }
  }
}

double Vlmm::logLoss(std::span<const int> sequence) const {
  if (sequence.empty()) return 0.0;
  double bits = 0.0;
  int state = startState();
  for (const int symbol : sequence) {
    bits -= std::log2(probability(state, symbol));
    state = next(state, symbol);
  }
  return bits / static_cast<double>(sequence.size());
}

std::vector<int> Vlmm::sample(int length, Rng& rng) const {
  std::vector<int> out;
  int state = startState();
  for (int i = 0; i < length; ++i) {
    const auto p = distribution(state);
    double u = rng.uniform();
    int symbol = 0;
    while (symbol + 1 < alphabet_ && u >= p[symbol]) u -= p[symbol++];
    out.push_back(symbol);
    state = next(state, symbol);
  }
  return out;
}

}  // namespace pirouette::motion
