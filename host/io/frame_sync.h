#pragma once
// Frames of several sources grouped into synchronised frame sets, in a bounded queue between the
// capture threads and the tracker. A real-time queue drops stale sets rather than fall behind:
// when a new set is complete and the queue is full, the oldest set waiting goes. Otherwise the
// capture threads wait for the tracker (no set is ever lost).
#include <chrono>
#include <condition_variable>
#include <deque>
#include <map>
#include <mutex>
#include <optional>
#include <string>
#include <vector>

#include <opencv2/core/mat.hpp>

namespace pirouette::io {

using LiveClock = std::chrono::steady_clock;

struct FrameSet {
  long index = 0;                // sets are numbered in order; a gap is a set dropped
  std::vector<cv::Mat> images;   // one per source
  LiveClock::time_point grabbed;  // when its last frame was grabbed
};

class FrameSync {
 public:
  // kIndex: set k is frame k of every source (files, folders). kTimestamp: a set is every
  // source's newest frame, formed as soon as each has a frame newer than the last set
  // (free-running devices, whose frame counts do not line up).
  enum class Match { kIndex, kTimestamp };

  FrameSync(int sources, Match match, std::size_t capacity, bool drop_stale);

  // From a source's thread: frame `index` of `source`. False when no more frames are wanted
  // (the sync is closed, or another source ended before this index): stop reading.
  bool push(int source, long index, cv::Mat image, LiveClock::time_point grabbed);
  // A source has no more frames after `frames` of them; `why` is said at the end of the run.
  void end(int source, long frames, const std::string& why);
  // No more sets: wakes every thread waiting in push or pop.
  void close();

  // The oldest set waiting, after at most `timeout`; nullopt when none came (see finished()).
  std::optional<FrameSet> pop(std::chrono::milliseconds timeout);
  // No set will come any more: closed, or a source ended and every set before it was taken.
  bool finished() const;

  long dropped() const;        // sets skipped before the last one popped
  std::string endReason() const;  // the first source's end, or "" when none ended

 private:
  struct Pending {
    std::vector<cv::Mat> images;
    int have = 0;
    LiveClock::time_point grabbed;
  };
  void addFrame(Pending& pending, int source, cv::Mat image, LiveClock::time_point grabbed);
  void enqueue(long index, Pending pending);
  bool finishedLocked() const;

  const int sources_;
  const Match match_;
  const std::size_t capacity_;
  const bool drop_stale_;
  mutable std::mutex mutex_;
  std::condition_variable changed_;
  std::map<long, Pending> pending_;  // kIndex: incomplete sets by index
  Pending newest_;                   // kTimestamp: each source's newest frame since the last set
  long next_index_ = 0;              // the index of the next set formed (kTimestamp) or wanted
  std::deque<FrameSet> queue_;
  long next_pop_ = 0;      // one past the last set popped
  long end_index_ = -1;    // sets from here on cannot be formed (a source ended); -1: none
  int ended_ = 0;
  bool closed_ = false;
  long dropped_ = 0;
  std::string end_reason_;
};

}  // namespace pirouette::io
