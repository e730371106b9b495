#pragma once
// The timing loop every `pirouette bench …` shares: one warm-up run, then runs until both 5
// runs and `min_seconds` have passed; the median wall time, the fastest, and the median of the
// pass's first device timestamp (the wall time where there is none, as on the CPU).
#include <algorithm>
#include <cstddef>
#include <vector>

#include "core/timer.h"

namespace pirouette::app {

struct Measurement {
  std::size_t repeats = 0;
  double median_ms = 0.0;
  double min_ms = 0.0;
  double device_median_ms = 0.0;  // timestamps; equals median_ms on the CPU
};

inline double median(std::vector<double> values) {
  std::sort(values.begin(), values.end());
  return values[values.size() / 2];
}

// `run()` does one pass; `timings()` returns its StageTimings (device first).
template <typename Run, typename Timings>
Measurement measure(Run&& run, Timings&& timings, double min_seconds) {
  run();  // warm caches and threads
  std::vector<double> wall, device;
  const Stopwatch total;
  while (wall.size() < 5 || total.seconds() < min_seconds) {
    const Stopwatch watch;
    run();
    wall.push_back(watch.seconds() * 1e3);
    const auto stages = timings();
    device.push_back(stages.empty() ? wall.back() : stages.front().ms);
  }
  return {wall.size(), median(wall), *std::min_element(wall.begin(), wall.end()), median(device)};
}

}  // namespace pirouette::app
