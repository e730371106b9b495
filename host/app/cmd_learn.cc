// `pirouette learn`: the behaviour model (clusters + VLMM) from motion-capture takes, and
// `pirouette learn --eval MODEL HELDOUT…`: held-out log-loss of the VLMM against a
// first-order Markov chain on the same clusters.
#include <algorithm>
#include <atomic>
#include <cmath>
#include <exception>
#include <memory>
#include <mutex>
#include <optional>

#include <fmt/format.h>

#include "app/commands.h"
#include "body/body_model.h"
#include "body/bvh.h"
#include "body/retarget.h"
#include "body/take_table.h"
#include "core/error.h"
#include "core/parallel.h"
#include "core/progress.h"
#include "core/timer.h"
#include "motion/features.h"
#include "motion/motion_model.h"

namespace pirouette::app {
namespace {

struct LearnCli {
  std::vector<std::string> files;
  std::string output;
  std::string eval_model;
  double fps = 30.0;
  int max_memory = 5;
  int start = 10;
  int clusters = 64;
  int patience = motion::LearnOptions().patience;
  std::string covariance = "pca:12";
  std::string fps_table;
};

// Retargets one take at the tracking rate and returns its feature rows.
Eigen::MatrixXd takeFeatures(const std::string& file, const LearnCli& cli, const body::TakeTable& table) {
  const std::optional<body::TakeTable::Entry> info = table.find(file);
  body::BvhReadOptions read;
  if (info && info->fps) read.frame_time = 1.0 / *info->fps;
  const body::BvhMotion motion = body::readBvh(file, read);
  body::RetargetOptions options;
  options.fps = cli.fps;
  options.start_frame = info && info->first_frame ? *info->first_frame : cli.start;
  const body::Retargeted take = body::retarget(motion, body::BodyModel::builtin(), options);
  return motion::featuresFromPoses(take.subject, take.poses);
}

// The takes are independent, so they are retargeted on all cores, each take on one thread
// (a take's frames are fitted in order, each warm-started from the last). The error of the
// first bad file in command-line order is the one reported, whatever thread met it first.
std::vector<Eigen::MatrixXd> allFeatures(const LearnCli& cli) {
  const body::TakeTable table = cli.fps_table.empty() ? body::TakeTable() : body::TakeTable::read(cli.fps_table);
  const std::size_t count = cli.files.size();
  std::vector<Eigen::MatrixXd> takes(count);
  std::vector<std::exception_ptr> failures(count);
  std::atomic<std::size_t> next = 0;
  std::mutex progress_mutex;
  long long done = 0;
  Progress progress("retarget", static_cast<long long>(count));
  parallelFor(std::min<std::size_t>(cpuThreadCount(), count), [&](std::size_t, std::size_t) {
    for (std::size_t i; (i = next++) < count;) {
      try {
        takes[i] = takeFeatures(cli.files[i], cli, table);
      } catch (...) {
        failures[i] = std::current_exception();
      }
      const std::lock_guard lock(progress_mutex);
      progress.update(++done);
    }
  }, 1);
  for (const auto& failure : failures) {
    if (failure) std::rethrow_exception(failure);
  }
  return takes;
}

motion::LearnOptions learnOptions(const LearnCli& cli) {
  motion::LearnOptions options;
  options.max_clusters = cli.clusters;
  options.patience = cli.patience;
  options.vlmm.max_memory = cli.max_memory;
  if (cli.covariance == "full") {
    options.covariance = motion::CovarianceChoice::kFull;
  } else if (cli.covariance == "diag") {
    options.covariance = motion::CovarianceChoice::kDiagonal;
  } else if (cli.covariance.starts_with("pca:")) {
    options.covariance = motion::CovarianceChoice::kPca;
    try {
      options.pca_dims = std::stoi(cli.covariance.substr(4));
    } catch (const std::exception&) {
      options.pca_dims = 0;
    }
    if (options.pca_dims < 1) throw CLI::ValidationError("--covariance", "pca:K needs K ≥ 1");
  } else {
    throw CLI::ValidationError("--covariance", "expected full, diag or pca:K");
  }
  return options;
}

void runLearn(const GlobalOptions& global, const LearnCli& cli) {
  const Stopwatch watch;
  motion::LearnOptions options = learnOptions(cli);
  options.seed = global.seed;
  const std::vector<Eigen::MatrixXd> takes = allFeatures(cli);
  std::unique_ptr<Progress> progress;
  options.progress = [&](int clusters, double) {
    if (!progress) progress = std::make_unique<Progress>("clusters (counting down)", clusters);
    progress->update(options.max_clusters - clusters + 1);
  };
  motion::MotionModel model = motion::learnMotionModel(body::BodyModel::builtin(), takes, options);
  progress.reset();
  long long frames = 0;
  double bits = 0.0;
  for (const auto& take : takes) {
    frames += take.rows();
    bits += model.logLoss(model.labels(take)) * take.rows();
  }
  std::string names;
  for (const auto& f : cli.files) names += (names.empty() ? "" : " ") + std::filesystem::path(f).filename().string();
  model.provenance = {{"created_by", fmt::format("pirouette {}", PIROUETTE_VERSION)},
                      {"files", names},
                      {"fps", fmt::format("{:g}", cli.fps)},
                      {"frames", std::to_string(frames)},
                      {"covariance", cli.covariance},
                      {"max_clusters", std::to_string(cli.clusters)},
                      {"patience", std::to_string(cli.patience)},
                      {"max_memory", std::to_string(cli.max_memory)},
                      {"vlmm_backoff", fmt::format("{:g}", model.vlmm_backoff)},
                      {"markov_backoff", fmt::format("{:g}", model.markov_backoff)},
                      {"seed", std::to_string(global.seed)}};
  motion::saveMotionModel(model, cli.output);
  // The paper's state counts (734 at memory 5, 1722 at 10 on its ballet data), for these clusters.
  std::vector<std::vector<int>> sequences;
  for (const auto& take : takes) sequences.push_back(motion::collapseRuns(model.labels(take)));
  std::string table;
  for (const int memory : {1, 5, 10}) {
    motion::VlmmOptions vlmm = options.vlmm;
    vlmm.max_memory = memory;
    vlmm.backoff = model.vlmm_backoff;
    table += fmt::format(" memory{}={}", memory,
                         motion::Vlmm::learn(sequences, static_cast<int>(model.clusters.size()), vlmm).stateCount());
  }
  fmt::print("vlmm_states_by_memory{}\n", table);
  fmt::print("clusters={} vlmm_states={} memory={} frames={} train_logloss={:.4f} time_s={:.1f}\n", model.clusters.size(),
             model.vlmm.stateCount(), cli.max_memory, frames, bits / std::max<long long>(frames, 1), watch.seconds());
}

void runEval(const LearnCli& cli) {
  const motion::MotionModel model = motion::loadMotionModel(cli.eval_model);
  const std::vector<Eigen::MatrixXd> takes = allFeatures(cli);
  double vlmm_bits = 0.0, markov_bits = 0.0, vlmm_change_bits = 0.0, markov_change_bits = 0.0;
  long long frames = 0, changes = 0;
  // Per frame, the stays (the same under both automata) dominate; per change is where they differ.
  fmt::print("{:<28} {:>7} {:>10} {:>10} {:>8} {:>10} {:>10}\n", "take", "frames", "vlmm", "markov", "changes",
             "vlmm/chg", "markov/chg");
  for (std::size_t i = 0; i < takes.size(); ++i) {
    const std::vector<int> labels = model.labels(takes[i]);
    const double v = model.logLoss(labels), m = model.logLoss(labels, true);
    const auto [vc, count] = model.changeBits(labels);
    const double mc = model.changeBits(labels, true).first;
    fmt::print("{:<28} {:>7} {:>10.4f} {:>10.4f} {:>8} {:>10.4f} {:>10.4f}\n",
               std::filesystem::path(cli.files[i]).filename().string(), labels.size(), v, m, count,
               vc / std::max(count, 1), mc / std::max(count, 1));
    vlmm_bits += v * labels.size();
    markov_bits += m * labels.size();
    vlmm_change_bits += vc;
    markov_change_bits += mc;
    frames += static_cast<long long>(labels.size());
    changes += count;
  }
  fmt::print("heldout_change_logloss vlmm={:.4f} markov={:.4f} changes={}   (bits per cluster change)\n",
             vlmm_change_bits / std::max<long long>(changes, 1), markov_change_bits / std::max<long long>(changes, 1),
             changes);
  fmt::print("heldout_logloss vlmm={:.4f} markov={:.4f} frames={}   (bits per frame)\n",
             vlmm_bits / std::max<long long>(frames, 1), markov_bits / std::max<long long>(frames, 1), frames);
}

}  // namespace

void addLearnCommand(CLI::App& app, const GlobalOptions& options) {
  auto cli = std::make_shared<LearnCli>();
  auto* learn = app.add_subcommand("learn", "Learn the behaviour model (clusters + VLMM) from BVH takes, or --eval one");
  learn->add_option("FILES", cli->files, "BVH takes")->required()->check(CLI::ExistingFile);
  auto* output = learn->add_option("-o,--output", cli->output, "Motion model file to write");
  learn->add_option("--eval", cli->eval_model, "Evaluate this model on FILES (held-out log-loss) instead of learning")
      ->check(CLI::ExistingFile)
      ->excludes(output);
  learn->add_option("--fps", cli->fps, "Tracking frame rate the takes are resampled to")->check(CLI::PositiveNumber)->capture_default_str();
  learn->add_option("--max-memory", cli->max_memory, "VLMM memory N")->check(CLI::Range(0, 32))->capture_default_str();
  learn->add_option("--start", cli->start, "First frame of each take (unless the fps table says)")
      ->check(CLI::NonNegativeNumber)
      ->capture_default_str();
  learn->add_option("--clusters", cli->clusters, "k_max of Figueiredo-Jain")->check(CLI::Range(1, 4096))->capture_default_str();
  learn->add_option("--patience", cli->patience,
                    "Stop counting clusters down after this many counts worse than the best (0: down to one, as Figueiredo-Jain)")
      ->check(CLI::NonNegativeNumber)
      ->capture_default_str();
  learn->add_option("--covariance", cli->covariance, "full, diag or pca:K (full in K principal components)")->capture_default_str();
  learn->add_option("--fps-table", cli->fps_table, "CSV with file, recorded_fps, first_usable_frame columns")
      ->check(CLI::ExistingFile);
  learn->callback([&options, cli] {
    if (cli->eval_model.empty() && cli->output.empty()) throw CLI::RequiredError("-o or --eval");
    learnOptions(*cli);  // validates --covariance before any work
    if (cli->eval_model.empty()) {
      runLearn(options, *cli);
    } else {
      runEval(*cli);
    }
  });
}

}  // namespace pirouette::app
