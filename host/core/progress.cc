#include "core/progress.h"

#include <unistd.h>

#include <cstdio>

namespace pirouette {

Progress::Progress(std::string label, long long total)
    : label_(std::move(label)), total_(total), enabled_(isatty(STDERR_FILENO) != 0) {}

Progress::~Progress() {
  if (enabled_ && last_percent_ >= 0) std::fputc('\n', stderr);
}

void Progress::update(long long done) {
  if (!enabled_ || total_ <= 0) return;
  const int percent = static_cast<int>(100 * done / total_);
  if (percent == last_percent_) return;
  last_percent_ = percent;
  std::fprintf(stderr, "\r%s  %lld/%lld  %3d%%", label_.c_str(), done, total_, percent);
  std::fflush(stderr);
}

}  // namespace pirouette
