#pragma once
// The subcommands of the `pirouette` command line, one file each.
#include <cstdint>
#include <string>

#include <CLI/CLI.hpp>

#include "gpu/backend.h"

namespace pirouette::app {

struct GlobalOptions {
  std::string backend = "auto";
  std::string device;
  std::uint64_t seed = 1;
  bool verbose = false;
};

gpu::ContextOptions contextOptions(const GlobalOptions& options);
gpu::Backend openBackend(const GlobalOptions& options);

void addDevicesCommand(CLI::App& app, const GlobalOptions& options);
void addDemoCommand(CLI::App& app, const GlobalOptions& options);
void addBenchCommand(CLI::App& app, const GlobalOptions& options);
void addBenchRenderCommand(CLI::App& bench, const GlobalOptions& options);  // under `bench`
void addBvhCommand(CLI::App& app, const GlobalOptions& options);
void addLearnCommand(CLI::App& app, const GlobalOptions& options);
void addSynthCommand(CLI::App& app, const GlobalOptions& options);
void addChoreoCommand(CLI::App& app, const GlobalOptions& options);
void addRenderCommand(CLI::App& app, const GlobalOptions& options);
void addHullCommand(CLI::App& app, const GlobalOptions& options);
void addBenchHullCommand(CLI::App& bench, const GlobalOptions& options);  // under `bench`
void addBenchBlobsCommand(CLI::App& bench, const GlobalOptions& options);  // under `bench`
void addBenchTrackCommand(CLI::App& bench, const GlobalOptions& options);  // under `bench`
void addEvalCommand(CLI::App& app, const GlobalOptions& options);
void addTrackCommand(CLI::App& app, const GlobalOptions& options);
void addCompareCommand(CLI::App& app, const GlobalOptions& options);
void addBlobsCommand(CLI::App& app, const GlobalOptions& options);
void addViewCommand(CLI::App& app, const GlobalOptions& options);
void addExportCommand(CLI::App& app, const GlobalOptions& options);

}  // namespace pirouette::app
