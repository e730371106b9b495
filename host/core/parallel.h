#pragma once
// A minimal parallel-for over an index range for the CPU reference paths. Each worker gets one
// contiguous chunk, so results never depend on the thread count.
#include <cstddef>
#include <functional>

namespace pirouette {

// Number of worker threads the CPU paths use (hardware concurrency, at least 1).
unsigned cpuThreadCount();

// Calls body(begin, end) on disjoint chunks covering [0, count), on up to cpuThreadCount()
// threads; small ranges run inline. Exceptions from any chunk are rethrown in the caller.
void parallelFor(std::size_t count, const std::function<void(std::size_t, std::size_t)>& body,
                 std::size_t min_chunk = 64);

}  // namespace pirouette
