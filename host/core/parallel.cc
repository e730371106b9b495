#include "core/parallel.h"

#include <algorithm>
#include <atomic>
#include <condition_variable>
#include <exception>
#include <mutex>
#include <thread>
#include <vector>

#include <pthread.h>
#if defined(__x86_64__) || defined(__i386__)
#include <immintrin.h>
#endif

namespace pirouette {
namespace {

// Set while a thread runs a chunk: a parallelFor inside one runs inline (the pool is busy with
// the outer one, and waiting on it would deadlock).
thread_local bool inside_chunk = false;

// Set in a forked child, whose copy of the pool has no threads (and may hold a locked mutex):
// the child runs its chunks inline.
std::atomic<bool> forked{false};

// A spinning thread's hint to the core (and its hyper-thread sibling) that it is waiting.
inline void cpuRelax() {
#if defined(__x86_64__) || defined(__i386__)
  _mm_pause();
#else
  std::this_thread::yield();
#endif
}

// cpuThreadCount() − 1 threads that live as long as the process and wait for jobs, so a
// parallelFor costs a wake-up rather than a thread start (~45 µs each on these VMs, which made
// two threads slower than one for work under ~0.1 ms). A job is a chunk count and a body; the
// caller works on it too, and the chunks go to whoever is free (which thread runs a chunk
// never changes what it computes).
class WorkerPool {
 public:
  // Never destroyed: a parallelFor from a static destructor or an atexit handler still finds
  // it, and the workers, asleep at exit, end with the process.
  static WorkerPool& instance() {
    static WorkerPool* pool = [] {
      pthread_atfork(nullptr, nullptr, [] { forked.store(true); });
      return new WorkerPool(cpuThreadCount() - 1);
    }();
    return *pool;
  }

  // Runs chunk(0) … chunk(chunks − 1); false (nothing run) while another caller has the pool.
  bool tryRun(std::size_t chunks, const std::function<void(std::size_t)>& chunk) {
    std::unique_lock busy(run_mutex_, std::try_to_lock);
    if (!busy.owns_lock()) return false;
    {
      std::lock_guard lock(mutex_);
      job_ = &chunk;
      chunks_ = chunks;
      next_.store(0);
      finished_.store(0);
      generation_.fetch_add(1);
    }
    wake_.notify_all();
    work();
    // The last chunks may still run on the workers; the job ends once none is inside it, so the
    // next job's fields are never written while a worker reads them.
    for (int spin = 0; spin < kSpins && finished_.load() < chunks; ++spin) cpuRelax();
    std::unique_lock lock(mutex_);
    done_.wait(lock, [&] { return finished_.load() >= chunks && active_ == 0; });
    job_ = nullptr;
    return true;
  }

 private:
  // Busy-wait iterations before sleeping: a job's end (the caller) and the next job's start
  // (the workers) usually come within microseconds; sleeping costs a futex wake-up.
  static constexpr int kSpins = 4000;

  explicit WorkerPool(unsigned threads) {
    try {
      for (unsigned t = 0; t < threads; ++t) workers_.emplace_back([this] { serve(); });
    } catch (...) {
      {
        std::lock_guard lock(mutex_);
        stop_ = true;
      }
      wake_.notify_all();
      for (std::thread& worker : workers_) worker.join();
      throw;
    }
  }

  void serve() {
    std::uint64_t seen = 0;
    for (;;) {
      for (int spin = 0; spin < kSpins && generation_.load() == seen; ++spin) cpuRelax();
      {
        std::unique_lock lock(mutex_);
        wake_.wait(lock, [&] { return stop_ || generation_.load() != seen; });
        if (stop_) return;
        seen = generation_.load();
        if (job_ == nullptr) continue;  // a job that ended before this worker woke
        ++active_;
      }
      work();
      std::lock_guard lock(mutex_);
      if (--active_ == 0) done_.notify_all();
    }
  }

  // Claims chunks until none is left.
  void work() {
    inside_chunk = true;
    for (std::size_t c; (c = next_.fetch_add(1)) < chunks_;) {
      (*job_)(c);
      finished_.fetch_add(1);
    }
    inside_chunk = false;
  }

  std::mutex run_mutex_;  // one job at a time
  std::mutex mutex_;
  std::condition_variable wake_, done_;
  const std::function<void(std::size_t)>* job_ = nullptr;
  std::size_t chunks_ = 0;
  std::atomic<std::size_t> next_{0}, finished_{0};
  std::atomic<std::uint64_t> generation_{0};
  int active_ = 0;
  bool stop_ = false;
  std::vector<std::thread> workers_;
};

}  // namespace

unsigned cpuThreadCount() { return std::max(1u, std::thread::hardware_concurrency()); }

void parallelFor(std::size_t count, const std::function<void(std::size_t, std::size_t)>& body,
                 std::size_t min_chunk) {
  const std::size_t chunks =
      std::min<std::size_t>(cpuThreadCount(), std::max<std::size_t>(1, count / min_chunk));
  if (chunks <= 1) {
    if (count > 0) body(0, count);
    return;
  }
  std::exception_ptr failure;
  std::mutex failure_mutex;
  const std::function<void(std::size_t)> run = [&](std::size_t chunk) {
    const std::size_t begin = count * chunk / chunks;
    const std::size_t end = count * (chunk + 1) / chunks;
    try {
      body(begin, end);
    } catch (...) {
      std::lock_guard lock(failure_mutex);
      if (!failure) failure = std::current_exception();
    }
  };
  // Inside a chunk, in a forked child, or while another thread's job has the pool: the chunks
  // one after another, here (the same chunks, so the same results).
  if (inside_chunk || forked.load() || !WorkerPool::instance().tryRun(chunks, run)) {
    const bool was_inside = inside_chunk;
    inside_chunk = true;
    for (std::size_t chunk = 0; chunk < chunks; ++chunk) run(chunk);
    inside_chunk = was_inside;
  }
  if (failure) std::rethrow_exception(failure);
}

}  // namespace pirouette
