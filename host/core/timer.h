#pragma once
#include <chrono>

namespace pirouette {

// Wall-clock stopwatch on the steady clock.
class Stopwatch {
 public:
  Stopwatch() : start_(std::chrono::steady_clock::now()) {}
  double seconds() const {
    return std::chrono::duration<double>(std::chrono::steady_clock::now() - start_).count();
  }
  // Seconds since the last lap (or the start), and a new lap begins: per-stage timing.
  double lap() {
    const auto now = std::chrono::steady_clock::now();
    const double elapsed = std::chrono::duration<double>(now - start_).count();
    start_ = now;
    return elapsed;
  }

 private:
  std::chrono::steady_clock::time_point start_;
};

}  // namespace pirouette

#include <string>

namespace pirouette {

// Time spent in one named stage of a batch (device timestamps or host wall clock).
struct StageTiming {
  std::string name;
  double ms = 0.0;
};

}  // namespace pirouette
