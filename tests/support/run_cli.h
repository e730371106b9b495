#pragma once
// Runs the built `pirouette` binary (PIROUETTE_BINARY) with extra environment variables and
// captures its exit code, stdout and stderr.
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <string>
#include <sys/wait.h>

#include "core/text_lines.h"

namespace pirouette::testing {

struct CliResult {
  int exit_code = -1;
  std::string out;
  std::string err;
};


// `env` is a prefix such as "VK_ICD_FILENAMES=/nonexistent"; `args` are shell words.
inline CliResult runCli(const std::string& args, const std::string& env = "") {
  static int call = 0;
  const auto dir = std::filesystem::temp_directory_path() /
                   ("pirouette_cli_" + std::to_string(::getpid()) + "_" + std::to_string(call++));
  std::filesystem::create_directories(dir);
  const std::string command = (env.empty() ? "" : "env " + env + " ") + PIROUETTE_BINARY + " " + args + " >" +
                              (dir / "out").string() + " 2>" + (dir / "err").string();
  const int status = std::system(command.c_str());
  CliResult result;
  result.exit_code = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
  result.out = readTextFile(dir / "out");
  result.err = readTextFile(dir / "err");
  std::filesystem::remove_all(dir);
  return result;
}

}  // namespace pirouette::testing
