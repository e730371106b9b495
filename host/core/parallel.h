#pragma once
// A parallel-for over an index range for the CPU paths. The range is cut into chunks by its
// length alone and the chunks run on a pool of threads kept for the process (parallel.cc), so
// results never depend on the thread count or on which thread runs which chunk.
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
