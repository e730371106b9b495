#include "motion/motion_model.h"

#include <cmath>
#include <fstream>
#include <limits>
#include <tuple>

#include <Eigen/Eigenvalues>
#include <fmt/format.h>
#include <fmt/os.h>

#include "core/error.h"
#include "core/text_lines.h"
#include "motion/features.h"

namespace pirouette::motion {
namespace {

constexpr int kFileVersion = 1;
constexpr double kMaxStay = 0.999;

Eigen::MatrixXd symmetricSqrt(const Eigen::MatrixXd& cov) {
  const Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> eigen(cov);
  return eigen.eigenvectors() * eigen.eigenvalues().cwiseMax(0.0).cwiseSqrt().asDiagonal() * eigen.eigenvectors().transpose();
}

Eigen::MatrixXd stack(const std::vector<Eigen::MatrixXd>& takes, int dims) {
  Eigen::Index rows = 0;
  for (const auto& t : takes) rows += t.rows();
  Eigen::MatrixXd all(rows, dims);
  Eigen::Index at = 0;
  for (const auto& t : takes) {
    all.middleRows(at, t.rows()) = t;
    at += t.rows();
  }
  return all;
}

// Figueiredo–Jain in the space the options ask for, clusters returned in the full space.
std::vector<Cluster> learnClusters(const Eigen::MatrixXd& data, const LearnOptions& options) {
  MixtureOptions mixture_options;
  mixture_options.max_components = options.max_clusters;
  mixture_options.patience = options.patience;
  mixture_options.seed = options.seed;
  mixture_options.progress = options.progress;
  std::vector<Cluster> clusters;
  const Eigen::Index d = data.cols();
  if (options.covariance == CovarianceChoice::kPca && options.pca_dims < d) {
    // Principal components of the data; full covariances in the first pca_dims of them, the
    // remaining variance spread evenly over the rest (probabilistic-PCA style).
    const Eigen::RowVectorXd centre = data.colwise().mean();
    const Eigen::MatrixXd centred = data.rowwise() - centre;
    const Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> eigen((centred.transpose() * centred) / data.rows());
    const Eigen::MatrixXd basis = eigen.eigenvectors().rightCols(options.pca_dims);  // largest eigenvalues last
    const double residual = eigen.eigenvalues().head(d - options.pca_dims).mean();
    const Eigen::MatrixXd reduced = centred * basis;
    const Mixture mixture = fitFigueiredoJain(reduced, mixture_options);
    const Eigen::MatrixXd rest = Eigen::MatrixXd::Identity(d, d) - basis * basis.transpose();
    for (const auto& c : mixture.components) {
      Cluster cluster;
      cluster.weight = c.weight;
      cluster.mean = centre.transpose() + basis * c.mean;
      cluster.cov = basis * c.cov * basis.transpose() + std::max(residual, 1e-12) * rest;
      clusters.push_back(std::move(cluster));
    }
  } else {
    mixture_options.covariance =
        options.covariance == CovarianceChoice::kDiagonal ? CovarianceModel::kDiagonal : CovarianceModel::kFull;
    for (const auto& c : fitFigueiredoJain(data, mixture_options).components) {
      clusters.push_back({c.weight, 0.0, c.mean, c.cov, Eigen::MatrixXd()});
    }
  }
  for (Cluster& c : clusters) {
    c.cov = 0.5 * (c.cov + c.cov.transpose());
    c.sqrt_cov = symmetricSqrt(c.cov);
  }
  return clusters;
}

std::string joinNumbers(const Eigen::VectorXd& v) {
  std::string out;
  for (Eigen::Index i = 0; i < v.size(); ++i) out += fmt::format(" {:.9g}", v[i]);
  return out;
}

void writeVlmm(fmt::ostream& out, const char* name, const Vlmm& vlmm) {
  out.print("{} {} {} {}\n", name, vlmm.alphabetSize(), vlmm.maxMemory(), vlmm.stateCount());
  for (int q = 0; q < vlmm.stateCount(); ++q) {
    out.print("state {}", vlmm.context(q).size());
    for (const int symbol : vlmm.context(q)) out.print(" {}", symbol);
    out.print("\ngamma");
    for (const double p : vlmm.distribution(q)) out.print(" {:.9g}", p);
    out.print("\ntau");
    for (const int next : vlmm.tau()[q]) out.print(" {}", next);
    out.print("\n");
  }
}

// Reads the file's lines in order.
class Reader {
 public:
  explicit Reader(const TextLines& file) : file_(file) {}
  const TextLine& next(std::string_view kind) {
    if (at_ >= file_.lines().size()) throw fileError(file_.source(), lastLine(), fmt::format("file ends, expected '{}'", kind));
    const TextLine& line = file_.lines()[at_++];
    if (line.fields[0] != kind) file_.fail(line, fmt::format("expected '{}', found '{}'", kind, line.fields[0]));
    return line;
  }
  bool peek(std::string_view kind) const { return at_ < file_.lines().size() && file_.lines()[at_].fields[0] == kind; }
  Eigen::VectorXd vector(std::string_view kind, int size) {
    const TextLine& line = next(kind);
    file_.expectFieldCount(line, static_cast<std::size_t>(size) + 1);
    Eigen::VectorXd v(size);
    for (int i = 0; i < size; ++i) v[i] = file_.number(line, static_cast<std::size_t>(i) + 1);
    return v;
  }
  int integer(const TextLine& line, std::size_t field, int min, int max) const {
    const double value = file_.number(line, field);
    if (value != std::floor(value) || value < min || value > max) {
      file_.fail(line, fmt::format("expected a whole number in {}..{}, found '{}'", min, max, line.fields[field]));
    }
    return static_cast<int>(value);
  }
  Vlmm vlmm(std::string_view name) {
    const TextLine& header = next(name);
    file_.expectFieldCount(header, 4);
    const int alphabet = integer(header, 1, 1, 1 << 20);
    const int memory = integer(header, 2, 0, 64);
    const int states = integer(header, 3, 1, 1 << 22);
    std::vector<std::vector<int>> contexts, tau;
    std::vector<std::vector<double>> gamma;
    for (int q = 0; q < states; ++q) {
      const TextLine& state = next("state");
      if (state.fields.size() < 2) file_.fail(state, "'state' needs its context length");
      const int length = integer(state, 1, 0, memory);
      file_.expectFieldCount(state, static_cast<std::size_t>(length) + 2);
      std::vector<int> context;
      for (int i = 0; i < length; ++i) context.push_back(integer(state, static_cast<std::size_t>(i) + 2, 0, alphabet - 1));
      const Eigen::VectorXd g = vector("gamma", alphabet);
      const TextLine& t = next("tau");
      file_.expectFieldCount(t, static_cast<std::size_t>(alphabet) + 1);
      std::vector<int> moves;
      for (int a = 0; a < alphabet; ++a) moves.push_back(integer(t, static_cast<std::size_t>(a) + 1, 0, states - 1));
      contexts.push_back(std::move(context));
      gamma.emplace_back(g.data(), g.data() + g.size());
      tau.push_back(std::move(moves));
    }
    try {
      return Vlmm(alphabet, memory, std::move(contexts), std::move(gamma), std::move(tau));
    } catch (const Error& e) {
      file_.fail(header, e.what());
    }
  }
  int lastLine() const { return file_.lines().empty() ? 1 : file_.lines().back().number; }
  bool done() const { return at_ >= file_.lines().size(); }
  const TextLines& file() const { return file_; }

 private:
  const TextLines& file_;
  std::size_t at_ = 0;
};

// Cross-validation folds of run-collapsed sequences: the takes themselves, or with fewer than
// three takes, each cut into four consecutive pieces.
std::vector<std::vector<int>> foldsOf(const std::vector<std::vector<int>>& collapsed) {
  if (collapsed.size() >= 3) return collapsed;
  constexpr std::size_t kPieces = 4;
  std::vector<std::vector<int>> folds;
  for (const auto& sequence : collapsed) {
    for (std::size_t p = 0; p < kPieces; ++p) {
      folds.emplace_back(sequence.begin() + static_cast<long>(sequence.size() * p / kPieces),
                         sequence.begin() + static_cast<long>(sequence.size() * (p + 1) / kPieces));
    }
  }
  return folds;
}

// The β of `grid` whose automata, each learned without one fold, give the least change bits on
// that fold, summed over folds.
double crossValidatedBackoff(const std::vector<std::vector<int>>& collapsed, int alphabet, VlmmOptions options,
                             const std::vector<double>& grid) {
  const std::vector<std::vector<int>> folds = foldsOf(collapsed);
  double best = options.backoff, best_bits = std::numeric_limits<double>::infinity();
  for (const double beta : grid) {
    options.backoff = beta;
    double bits = 0.0;
    for (std::size_t f = 0; f < folds.size(); ++f) {
      std::vector<std::vector<int>> rest;
      for (std::size_t g = 0; g < folds.size(); ++g) {
        if (g != f) rest.push_back(folds[g]);
      }
      bits += changeBits(Vlmm::learn(rest, alphabet, options), folds[f]);
    }
    if (bits < best_bits) {
      best_bits = bits;
      best = beta;
    }
  }
  return best;
}

// Learns an automaton with β cross-validated over `grid` (or options.backoff when it is empty).
std::pair<Vlmm, double> learnAutomaton(const std::vector<std::vector<int>>& collapsed, int alphabet, VlmmOptions options,
                                       const std::vector<double>& grid) {
  if (!grid.empty()) options.backoff = crossValidatedBackoff(collapsed, alphabet, options, grid);
  return {Vlmm::learn(collapsed, alphabet, options), options.backoff};
}

}  // namespace

std::vector<int> collapseRuns(const std::vector<int>& labels) {
  std::vector<int> out;
  for (const int l : labels) {
    if (out.empty() || out.back() != l) out.push_back(l);
  }
  return out;
}

double changeBits(const Vlmm& automaton, const std::vector<int>& collapsed) {
  if (collapsed.empty()) return 0.0;
  double bits = 0.0;
  int state = automaton.next(automaton.startState(), collapsed[0]);
  for (std::size_t t = 1; t < collapsed.size(); ++t) {
    bits -= std::log2(automaton.probability(state, collapsed[t]) / (1.0 - automaton.probability(state, collapsed[t - 1])));
    state = automaton.next(state, collapsed[t]);
  }
  return bits;
}

std::pair<double, int> MotionModel::changeBits(const std::vector<int>& labels, bool use_markov) const {
  const std::vector<int> collapsed = collapseRuns(labels);
  return {motion::changeBits(use_markov ? markov : vlmm, collapsed), static_cast<int>(collapsed.size()) - 1};
}

std::vector<int> MotionModel::labels(const Eigen::MatrixXd& features) const {
  if (features.cols() != dimension()) throw Error("features of the wrong dimension for the motion model");
  Mixture mixture;
  for (const Cluster& c : clusters) mixture.components.push_back({c.weight, c.mean, c.cov});
  return mixture.labels(features);
}

double MotionModel::logLoss(const std::vector<int>& labels, bool use_markov) const {
  const Vlmm& automaton = use_markov ? markov : vlmm;
  if (labels.empty()) return 0.0;
  double bits = -std::log2(automaton.probability(automaton.startState(), labels[0]));
  int state = automaton.next(automaton.startState(), labels[0]);
  for (std::size_t t = 1; t < labels.size(); ++t) {
    const int from = labels[t - 1], to = labels[t];
    const double stay = clusters.at(from).stay;
    if (to == from) {
      bits -= std::log2(stay);
    } else {
      bits -= std::log2((1.0 - stay) * automaton.probability(state, to) / (1.0 - automaton.probability(state, from)));
      state = automaton.next(state, to);
    }
  }
  return bits / static_cast<double>(labels.size());
}

MotionModel learnMotionModel(const body::BodyModel& body, const std::vector<Eigen::MatrixXd>& takes,
                             const LearnOptions& options) {
  const int dims = featureDimension(body);
  for (const auto& take : takes) {
    if (take.cols() != dims) throw Error("learnMotionModel: features of the wrong dimension");
  }
  const Eigen::MatrixXd all = stack(takes, dims);
  if (all.rows() == 0) throw Error("learnMotionModel: no frames to learn from");
  MotionModel model;
  for (int d = 0; d < static_cast<int>(body.dofs().size()); ++d) model.dof_names.push_back(body.poseName(body::kRootDofs + d));
  model.clusters = learnClusters(all, options);

  std::vector<std::vector<int>> collapsed;
  std::vector<double> frames(model.clusters.size(), 0.0), runs(model.clusters.size(), 0.0);
  for (const auto& take : takes) {
    const std::vector<int> labels = model.labels(take);
    for (std::size_t t = 0; t < labels.size(); ++t) {
      frames[labels[t]] += 1;
      if (t == 0 || labels[t] != labels[t - 1]) runs[labels[t]] += 1;
    }
    collapsed.push_back(collapseRuns(labels));
  }
  for (std::size_t k = 0; k < model.clusters.size(); ++k) {
    model.clusters[k].stay = frames[k] > 0 ? std::min(kMaxStay, (frames[k] - runs[k]) / frames[k]) : 0.0;
  }
  const int alphabet = static_cast<int>(model.clusters.size());
  std::tie(model.vlmm, model.vlmm_backoff) = learnAutomaton(collapsed, alphabet, options.vlmm, options.backoff_grid);
  VlmmOptions first_order = options.vlmm;
  first_order.max_memory = 1;
  first_order.prune = false;
  first_order.min_context_probability = 0.0;
  std::tie(model.markov, model.markov_backoff) = learnAutomaton(collapsed, alphabet, first_order, options.backoff_grid);
  return model;
}

void saveMotionModel(const MotionModel& model, const std::filesystem::path& path) {
  const std::filesystem::path partial = path.string() + ".partial";
  {
    auto out = fmt::output_file(partial.string());
    out.print("pirouette-motion {}\n", kFileVersion);
    for (const auto& [key, value] : model.provenance) out.print("provenance {} {}\n", key, value);
    out.print("dofs {}", model.dof_names.size());
    for (const auto& name : model.dof_names) out.print(" {}", name);
    out.print("\nclusters {}\n", model.clusters.size());
    for (const Cluster& c : model.clusters) {
      out.print("cluster {:.9g} {:.9g}\nmean{}\n", c.weight, c.stay, joinNumbers(c.mean));
      for (Eigen::Index r = 0; r < c.cov.rows(); ++r) out.print("cov{}\n", joinNumbers(c.cov.row(r).transpose()));
      for (Eigen::Index r = 0; r < c.sqrt_cov.rows(); ++r) out.print("sqrt{}\n", joinNumbers(c.sqrt_cov.row(r).transpose()));
    }
    writeVlmm(out, "vlmm", model.vlmm);
    writeVlmm(out, "markov", model.markov);
  }
  std::filesystem::rename(partial, path);
}

MotionModel parseMotionModel(std::string_view text, const std::string& source_name) {
  const TextLines file(text, source_name);
  file.expectHeader("pirouette-motion", kFileVersion);
  Reader reader(file);
  reader.next("pirouette-motion");
  MotionModel model;
  while (reader.peek("provenance")) {
    const TextLine& line = reader.next("provenance");
    if (line.fields.size() < 2) file.fail(line, "'provenance' needs a key");
    std::string value;
    for (std::size_t f = 2; f < line.fields.size(); ++f) {
      if (f > 2) value += ' ';
      value += line.fields[f];
    }
    model.provenance.emplace_back(std::string(line.fields[1]), value);
  }
  const TextLine& dofs = reader.next("dofs");
  if (dofs.fields.size() < 2) file.fail(dofs, "'dofs' needs a count");
  const int count = reader.integer(dofs, 1, 1, 4096);
  file.expectFieldCount(dofs, static_cast<std::size_t>(count) + 2);
  for (int i = 0; i < count; ++i) model.dof_names.emplace_back(dofs.fields[static_cast<std::size_t>(i) + 2]);
  const int d = model.dimension();
  const TextLine& clusters = reader.next("clusters");
  file.expectFieldCount(clusters, 2);
  const int k = reader.integer(clusters, 1, 1, 1 << 16);
  for (int c = 0; c < k; ++c) {
    const TextLine& header = reader.next("cluster");
    file.expectFieldCount(header, 3);
    Cluster cluster;
    cluster.weight = file.number(header, 1);
    cluster.stay = file.number(header, 2);
    if (!(cluster.weight > 0 && cluster.weight <= 1)) file.fail(header, "cluster weight must be in (0, 1]");
    if (!(cluster.stay >= 0 && cluster.stay < 1)) file.fail(header, "stay probability must be in [0, 1)");
    cluster.mean = reader.vector("mean", d);
    cluster.cov.resize(d, d);
    cluster.sqrt_cov.resize(d, d);
    for (int r = 0; r < d; ++r) cluster.cov.row(r) = reader.vector("cov", d).transpose();
    for (int r = 0; r < d; ++r) cluster.sqrt_cov.row(r) = reader.vector("sqrt", d).transpose();
    if (!cluster.cov.isApprox(cluster.cov.transpose(), 1e-6)) file.fail(header, "cluster covariance is not symmetric");
    if (!(cluster.sqrt_cov * cluster.sqrt_cov).isApprox(cluster.cov, 1e-4)) file.fail(header, "sqrt does not square to cov");
    model.clusters.push_back(std::move(cluster));
  }
  model.vlmm = reader.vlmm("vlmm");
  model.markov = reader.vlmm("markov");
  if (model.vlmm.alphabetSize() != k || model.markov.alphabetSize() != k) {
    throw fileError(source_name, reader.lastLine(), "the automata's alphabets do not match the clusters");
  }
  if (!reader.done()) throw fileError(source_name, reader.lastLine(), "unexpected lines after the automata");
  return model;
}

MotionModel loadMotionModel(const std::filesystem::path& path) { return parseMotionModel(readTextFile(path), path.string()); }

}  // namespace pirouette::motion
