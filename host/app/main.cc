// pirouette: real-time markerless multi-camera 3-D human body tracking.
#include <cstdio>
#include <exception>

#include <CLI/CLI.hpp>
#include <fmt/format.h>

#include "app/commands.h"
#include "core/error.h"
#include "core/log.h"
#include "gpu/devices.h"

namespace pirouette::app {

gpu::ContextOptions contextOptions(const GlobalOptions& options) {
  gpu::ContextOptions context;
  context.device = options.device;
  return context;
}

gpu::Backend openBackend(const GlobalOptions& options) {
  return gpu::Backend::open(gpu::parseBackendKind(options.backend), contextOptions(options));
}

namespace {

constexpr int kUsageError = 2;

int run(int argc, char** argv) {
  CLI::App app("pirouette: real-time markerless multi-camera 3-D human body tracking", "pirouette");
  app.set_version_flag("--version", fmt::format("pirouette {}", PIROUETTE_VERSION));
  app.require_subcommand(1);
  GlobalOptions options;
  app.add_option("--backend", options.backend, "Compute backend: auto (Vulkan if a device exists), vulkan, cpu")
      ->check(CLI::IsMember({"auto", "vulkan", "cpu"}))
      ->capture_default_str();
  app.add_option("--device", options.device,
                 "Vulkan device: index or part of its name (default: $PIROUETTE_DEVICE, else the best)");
  app.add_option("--seed", options.seed, "Seed of every random choice")->capture_default_str();
  app.add_flag("-v,--verbose", options.verbose, "Debug logging on stderr");
  app.parse_complete_callback([&] { initLogging(options.verbose); });
  // The global options work after the subcommand too (`pirouette hull SEQ --backend cpu`): a
  // subcommand passes the options it does not know up to here.
  app.fallthrough();

  addDevicesCommand(app, options);
  addDemoCommand(app, options);
  addBenchCommand(app, options);
  addBvhCommand(app, options);
  addLearnCommand(app, options);
  addSynthCommand(app, options);
  addChoreoCommand(app, options);
  addRenderCommand(app, options);
  addHullCommand(app, options);
  addBlobsCommand(app, options);
  addEvalCommand(app, options);
  addTrackCommand(app, options);
  addCompareCommand(app, options);
  addViewCommand(app, options);
  addExportCommand(app, options);

  try {
    app.parse(argc, argv);
  } catch (const CLI::Success& e) {
    return app.exit(e);  // --help, --version
  } catch (const CLI::ParseError& e) {
    std::fprintf(stderr, "pirouette: %s (see --help)\n", e.what());
    return kUsageError;
  }
  if (const std::size_t errors = gpu::validationErrorsInProcess(); errors > 0) {
    std::fprintf(stderr, "pirouette: %zu Vulkan validation error(s)\n", errors);
    return 1;
  }
  return 0;
}

}  // namespace
}  // namespace pirouette::app

int main(int argc, char** argv) {
  try {
    return pirouette::app::run(argc, argv);
  } catch (const std::exception& e) {
    std::fprintf(stderr, "pirouette: %s\n", e.what());
    return 1;
  }
}
