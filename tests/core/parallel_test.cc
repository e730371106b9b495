#include "core/parallel.h"

#include <algorithm>
#include <atomic>
#include <chrono>
#include <set>
#include <mutex>
#include <stdexcept>
#include <thread>
#include <vector>

#include <gtest/gtest.h>

namespace pirouette {
namespace {

// Every index once, in chunks that depend on the count alone.
std::vector<int> visits(std::size_t count, std::vector<std::pair<std::size_t, std::size_t>>* chunks = nullptr) {
  std::vector<int> seen(count, 0);
  std::mutex mutex;
  parallelFor(count, [&](std::size_t begin, std::size_t end) {
    for (std::size_t i = begin; i < end; ++i) ++seen[i];
    if (chunks) {
      std::lock_guard lock(mutex);
      chunks->push_back({begin, end});
    }
  }, 1);
  return seen;
}

TEST(ParallelFor, VisitsEveryIndexOnceInChunksSetByTheCountAlone) {
  for (const std::size_t count : {0u, 1u, 2u, 7u, 1000u}) {
    std::vector<std::pair<std::size_t, std::size_t>> first, again;
    EXPECT_EQ(visits(count, &first), std::vector<int>(count, 1)) << count;
    visits(count, &again);
    std::sort(first.begin(), first.end());
    std::sort(again.begin(), again.end());
    EXPECT_EQ(first, again) << count;
    EXPECT_LE(first.size(), cpuThreadCount());
  }
}

// With more than one CPU the chunks run on more than one thread (a slow chunk keeps the caller
// busy while another thread takes the other).
TEST(ParallelFor, SharesTheChunksAmongThreads) {
  if (cpuThreadCount() < 2) GTEST_SKIP() << "one CPU: every chunk runs on the caller";
  std::mutex mutex;
  std::set<std::thread::id> threads;
  parallelFor(cpuThreadCount(), [&](std::size_t, std::size_t) {
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
    std::lock_guard lock(mutex);
    threads.insert(std::this_thread::get_id());
  }, 1);
  EXPECT_GT(threads.size(), 1u);
}

// A parallelFor inside a chunk runs there, on the same chunks: no deadlock, the same visits.
TEST(ParallelFor, NestedCallsRunInline) {
  std::vector<std::vector<int>> inner(64);
  parallelFor(inner.size(), [&](std::size_t begin, std::size_t end) {
    for (std::size_t i = begin; i < end; ++i) inner[i] = visits(100 + i);
  }, 1);
  for (std::size_t i = 0; i < inner.size(); ++i) EXPECT_EQ(inner[i], std::vector<int>(100 + i, 1)) << i;
}

// Two threads calling at once: one gets the workers, the other runs its chunks itself.
TEST(ParallelFor, CallersOnSeveralThreadsAllFinish) {
  std::atomic<int> wrong{0};
  std::vector<std::thread> callers;
  for (int t = 0; t < 4; ++t) {
    callers.emplace_back([&] {
      for (int round = 0; round < 200; ++round)
        if (visits(257) != std::vector<int>(257, 1)) ++wrong;
    });
  }
  for (std::thread& caller : callers) caller.join();
  EXPECT_EQ(wrong.load(), 0);
}

TEST(ParallelFor, AChunksExceptionReachesTheCaller) {
  EXPECT_THROW(parallelFor(100, [](std::size_t begin, std::size_t) {
    if (begin > 0) throw std::runtime_error("chunk failed");
  }, 1), std::runtime_error);
  EXPECT_EQ(visits(100), std::vector<int>(100, 1)) << "the pool works after a failure";
}

}  // namespace
}  // namespace pirouette
