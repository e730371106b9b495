#pragma once
// Logging goes through spdlog to stderr, so stdout stays free for results (JSON, tables).
#include <spdlog/spdlog.h>

namespace pirouette {

// Sets up the stderr logger once; `verbose` lowers the level to debug.
void initLogging(bool verbose);

}  // namespace pirouette
