#include "core/log.h"

#include <spdlog/sinks/stdout_color_sinks.h>

namespace pirouette {

void initLogging(bool verbose) {
  auto logger = spdlog::stderr_color_st("pirouette");
  logger->set_pattern("%^%l%$: %v");
  logger->set_level(verbose ? spdlog::level::debug : spdlog::level::info);
  spdlog::set_default_logger(logger);
}

}  // namespace pirouette
