// `pirouette choreo NAME -o CLIP.bvh`: a take of the built-in choreography (keyframed dance and
// everyday phrases, varied per seed), written as BVH on the body model's skeleton;
// `pirouette choreo --list`: the takes there are.
#include <memory>
#include <optional>

#include <fmt/format.h>

#include "app/commands.h"
#include "body/body_model.h"
#include "body/bvh.h"
#include "body/choreography.h"
#include "body/retarget.h"
#include "core/timer.h"

namespace pirouette::app {
namespace {

struct ChoreoCli {
  std::string name;
  std::string output;
  double fps = 30.0;
  std::optional<double> duration;
  bool list = false;
};

body::TakeOptions takeOptions(const GlobalOptions& global, const ChoreoCli& cli) {
  body::TakeOptions options;
  options.seed = global.seed;
  options.fps = cli.fps;
  options.training_seconds = cli.duration.value_or(body::kDefaultTrainingSeconds);
  return options;
}

void printTakeList(const body::TakeOptions& options) {
  for (const body::TakeInfo& take : body::listTakes(options)) {
    fmt::print("{:<13} {:6.1f} s  {}\n", take.name, take.seconds, take.about);
  }
}

void writeTake(const body::TakeOptions& options, const ChoreoCli& cli) {
  const Stopwatch watch;
  const body::Take take = body::makeTake(cli.name, options);
  body::writeBvh(body::modelToBvh(body::BodyModel::builtin(), take.poses, take.fps), cli.output);
  fmt::print("take={} frames={} seconds={:.2f} phrases={} time_s={:.2f}\n", take.name, take.poses.size(), take.seconds(),
             take.phrases.size(), watch.seconds());
}

}  // namespace

void addChoreoCommand(CLI::App& app, const GlobalOptions& options) {
  auto cli = std::make_shared<ChoreoCli>();
  auto* choreo = app.add_subcommand("choreo", "Write a take of the built-in choreography as BVH (--list: the takes)");
  auto* name = choreo->add_option("NAME", cli->name, "A phrase's name, training, test, or a .phrase file");
  choreo->add_flag("--list", cli->list, "List the takes: name, duration at these options, description")->excludes(name);
  choreo->add_option("-o,--output", cli->output, "BVH to write");
  choreo->add_option("--fps", cli->fps, "Frame rate")->check(CLI::Range(1.0, 1000.0))->capture_default_str();
  choreo->add_option("--duration", cli->duration, "Length of the training take (s; default 240)")
      ->check(CLI::Range(1.0, 24 * 3600.0));
  choreo->callback([&options, cli] {
    if (cli->list) {
      printTakeList(takeOptions(options, *cli));
      return;
    }
    if (cli->name.empty()) throw CLI::RequiredError("NAME or --list");
    if (cli->output.empty()) throw CLI::RequiredError("-o");
    if (cli->duration && cli->name != "training") throw CLI::ValidationError("--duration", "applies to the training take only");
    writeTake(takeOptions(options, *cli), *cli);
  });
}

}  // namespace pirouette::app
