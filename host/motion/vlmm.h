#pragma once
// Variable Length Markov Model over a finite alphabet (paper §3.2): Ron, Singer & Tishby,
// "The power of amnesia" (1996). A prediction suffix tree (PST) is learned from symbol
// sequences with memory up to N, then turned into a probabilistic finite-state automaton
// M = (Q, Σ, τ, γ, s).
//
// Learning keeps a context s (and all its suffixes) when it occurs with probability ≥ P_min
// and, for some symbol σ, P(σ|s) ≥ (1+α)·γ_min and P(σ|s) differs from P(σ|suffix(s)) by a
// factor ≥ r, and — optionally, our addition against sampling noise in rare contexts — its
// next-symbol counts pass a G-test against the parent's distribution.
// Next-symbol distributions are smoothed twice: the counts of a context are shrunk towards its
// parent's distribution (a Dirichlet prior of `backoff` pseudo-counts centred on the parent:
// P̃(σ|s) = (n(s,σ) + β·P̃(σ|suffix s)) / (n(s) + β), so rarely seen long contexts lean on
// shorter ones), then γ(s,σ) = (1 − |Σ|γ_min)·P̃(σ|s) + γ_min.
//
// The automaton: the PST's node set, closed so that every node's prefix (the node without its
// newest symbol) is a node too. Then "the longest suffix of the history that is a node" can be
// tracked one symbol at a time, τ(q,σ) = longest node suffix of qσ, and each state predicts
// with the distribution of its longest suffix that the PST itself kept, which is exactly the
// PST's prediction. The start distribution s puts all mass on the empty context.
#include <cstdint>
#include <span>
#include <vector>

#include "core/random.h"

namespace pirouette::motion {

struct VlmmOptions {
  int max_memory = 5;                      // N
  double min_context_probability = 1e-3;   // P_min
  double smoothing = 0.01;                 // |Σ|·γ_min: the probability mass spread evenly
  double alpha = 0.0;                      // (1+α)·γ_min: a prediction that matters
  double ratio = 1.05;                     // r
  bool prune = true;  // false: keep every context seen with P ≥ P_min (a full N-th order chain)
  double backoff = 8.0;  // β
  // An optional G-test against the parent, at this many standard deviations (3.09: 0.1 %);
  // < 0: off, Ron–Singer–Tishby as published. Off by default: on the CMU takes the back-off
  // already tames rare contexts, and pruning them cost held-out log-loss (closing note, issue 4).
  double significance_z = -1.0;
};

class Vlmm {
 public:
  // `sequences`: symbols in [0, alphabet). Throws Error for symbols out of range.
  static Vlmm learn(const std::vector<std::vector<int>>& sequences, int alphabet, const VlmmOptions& options);

  // Builds an automaton from its parts (model files); throws Error if they are inconsistent.
  Vlmm(int alphabet, int max_memory, std::vector<std::vector<int>> contexts, std::vector<std::vector<double>> gamma,
       std::vector<std::vector<int>> tau);

  int alphabetSize() const { return alphabet_; }
  int maxMemory() const { return max_memory_; }
  int stateCount() const { return static_cast<int>(contexts_.size()); }
  int startState() const { return 0; }  // the empty context
  const std::vector<int>& context(int state) const { return contexts_.at(state); }  // oldest symbol first
  int next(int state, int symbol) const { return tau_.at(state).at(symbol); }     // τ
  double probability(int state, int symbol) const { return gamma_.at(state).at(symbol); }  // γ
  std::span<const double> distribution(int state) const { return gamma_.at(state); }
  const std::vector<std::vector<double>>& gamma() const { return gamma_; }
  const std::vector<std::vector<int>>& tau() const { return tau_; }
  const std::vector<std::vector<int>>& contexts() const { return contexts_; }

  // Average −log₂ γ per symbol of `sequence`, from the start state.
  double logLoss(std::span<const int> sequence) const;
  // Traverses the automaton for `length` symbols.
  std::vector<int> sample(int length, Rng& rng) const;

 Vlmm() = default;  // an empty automaton, to be assigned

 private:
  void check() const;

  int alphabet_ = 0;
  int max_memory_ = 0;
  std::vector<std::vector<int>> contexts_;
  std::vector<std::vector<double>> gamma_;
  std::vector<std::vector<int>> tau_;
};

}  // namespace pirouette::motion
