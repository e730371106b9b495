#include "io/frame_sync.h"

#include <algorithm>

namespace pirouette::io {

FrameSync::FrameSync(int sources, Match match, std::size_t capacity, bool drop_stale)
    : sources_(sources), match_(match), capacity_(std::max<std::size_t>(capacity, 1)), drop_stale_(drop_stale) {
  newest_.images.resize(sources_);
}

bool FrameSync::push(int source, long index, cv::Mat image, LiveClock::time_point grabbed) {
  std::unique_lock lock(mutex_);
  const auto unwanted = [&] { return closed_ || (end_index_ >= 0 && index >= end_index_); };
  // Without dropping, a source may run ahead of the tracker by the queue's length at most.
  if (match_ == Match::kIndex && !drop_stale_)
    changed_.wait(lock, [&] { return unwanted() || index < next_pop_ + static_cast<long>(capacity_); });
  if (unwanted()) return false;
  if (match_ == Match::kTimestamp) {
    addFrame(newest_, source, std::move(image), grabbed);
    if (newest_.have == sources_) {
      enqueue(next_index_++, std::move(newest_));
      newest_ = Pending{};
      newest_.images.resize(sources_);
    }
  } else if (index >= next_index_) {  // a frame of a set older than one already formed is stale
    Pending& pending = pending_[index];
    if (pending.images.empty()) pending.images.resize(sources_);
    addFrame(pending, source, std::move(image), grabbed);
    if (pending.have == sources_) {
      Pending complete = std::move(pending);
      pending_.erase(pending_.begin(), pending_.upper_bound(index));  // older incomplete sets can no longer go out in order
      enqueue(index, std::move(complete));
      next_index_ = index + 1;
    }
  }
  changed_.notify_all();
  return true;
}

void FrameSync::addFrame(Pending& pending, int source, cv::Mat image, LiveClock::time_point grabbed) {
  if (pending.images[source].empty()) ++pending.have;
  pending.images[source] = std::move(image);
  pending.grabbed = std::max(pending.grabbed, grabbed);
}

void FrameSync::enqueue(long index, Pending pending) {
  queue_.push_back({index, std::move(pending.images), pending.grabbed});
  if (drop_stale_ && queue_.size() > capacity_) queue_.pop_front();  // counted as a gap when popped
}

void FrameSync::end(int, long frames, const std::string& why) {
  const std::lock_guard lock(mutex_);
  ++ended_;
  if (end_reason_.empty()) end_reason_ = why;
  // Index sets at or past the end cannot be formed; free-running sets stop with the first end.
  const long end = match_ == Match::kIndex ? frames : next_index_;
  end_index_ = end_index_ < 0 ? end : std::min(end_index_, end);
  pending_.erase(pending_.lower_bound(end_index_), pending_.end());
  changed_.notify_all();
}

void FrameSync::close() {
  const std::lock_guard lock(mutex_);
  closed_ = true;
  changed_.notify_all();
}

std::optional<FrameSet> FrameSync::pop(std::chrono::milliseconds timeout) {
  std::unique_lock lock(mutex_);
  changed_.wait_for(lock, timeout, [&] { return !queue_.empty() || finishedLocked(); });
  if (queue_.empty()) return std::nullopt;
  FrameSet set = std::move(queue_.front());
  queue_.pop_front();
  dropped_ += set.index - next_pop_;
  next_pop_ = set.index + 1;
  changed_.notify_all();
  return set;
}

bool FrameSync::finishedLocked() const {
  if (!queue_.empty()) return false;
  return closed_ || ended_ == sources_ || (end_index_ >= 0 && next_index_ >= end_index_);
}

bool FrameSync::finished() const {
  const std::lock_guard lock(mutex_);
  return finishedLocked();
}

long FrameSync::dropped() const {
  const std::lock_guard lock(mutex_);
  return dropped_;
}

std::string FrameSync::endReason() const {
  const std::lock_guard lock(mutex_);
  return end_reason_;
}

}  // namespace pirouette::io
