// Frame sets: matched by index or by timestamp, stale sets dropped and counted in real time,
// none lost otherwise, and the end of a source ending the run after the sets before it.
#include "io/frame_sync.h"

#include <thread>

#include <gtest/gtest.h>

namespace pirouette::io {
namespace {

using std::chrono::milliseconds;

// A 1×1 image holding `value`, to tell frames apart.
cv::Mat frame(int value) { return cv::Mat(1, 1, CV_32SC1, cv::Scalar(value)); }
int valueOf(const cv::Mat& image) { return image.at<int>(0, 0); }

TEST(FrameSync, WithoutDroppingEverySetComesInOrderWhateverTheSourcesPace) {
  constexpr int kSources = 3, kFrames = 40;
  FrameSync sync(kSources, FrameSync::Match::kIndex, 2, false);
  std::vector<std::thread> threads;
  for (int s = 0; s < kSources; ++s)
    threads.emplace_back([&, s] {
      for (int i = 0; i < kFrames; ++i) {
        if (s == 1 && i % 7 == 0) std::this_thread::sleep_for(milliseconds(2));  // one source is slower
        ASSERT_TRUE(sync.push(s, i, frame(100 * s + i), LiveClock::now()));
      }
      sync.end(s, kFrames, "done");
    });
  std::vector<long> seen;
  while (auto set = sync.pop(milliseconds(1000))) {
    for (int s = 0; s < kSources; ++s) EXPECT_EQ(valueOf(set->images[s]), 100 * s + set->index);
    seen.push_back(set->index);
  }
  for (std::thread& thread : threads) thread.join();
  ASSERT_EQ(seen.size(), static_cast<std::size_t>(kFrames));
  for (int i = 0; i < kFrames; ++i) EXPECT_EQ(seen[i], i);
  EXPECT_EQ(sync.dropped(), 0);
  EXPECT_TRUE(sync.finished());
}

TEST(FrameSync, RealTimeKeepsTheNewestSetsAndCountsTheOthersDropped) {
  FrameSync sync(2, FrameSync::Match::kIndex, 2, true);
  for (int i = 0; i < 10; ++i)
    for (int s = 0; s < 2; ++s) EXPECT_TRUE(sync.push(s, i, frame(i), LiveClock::now()));
  EXPECT_EQ(sync.pop(milliseconds(0))->index, 8);
  EXPECT_EQ(sync.pop(milliseconds(0))->index, 9);
  EXPECT_FALSE(sync.pop(milliseconds(0)));
  EXPECT_EQ(sync.dropped(), 8);
  // A late frame of a set older than the newest formed is stale: it forms nothing.
  EXPECT_TRUE(sync.push(0, 5, frame(5), LiveClock::now()));
  EXPECT_TRUE(sync.push(1, 5, frame(5), LiveClock::now()));
  EXPECT_FALSE(sync.pop(milliseconds(0)));
}

TEST(FrameSync, ASourceThatEndsEndsTheRunAfterTheSetsBeforeIt) {
  FrameSync sync(2, FrameSync::Match::kIndex, 8, false);
  for (int i = 0; i < 3; ++i) EXPECT_TRUE(sync.push(1, i, frame(i), LiveClock::now()));
  sync.end(1, 3, "source 'b' ended after 3 frames");
  EXPECT_FALSE(sync.finished());  // sets 0..2 can still be formed
  for (int i = 0; i < 3; ++i) EXPECT_TRUE(sync.push(0, i, frame(i), LiveClock::now()));
  EXPECT_FALSE(sync.push(0, 3, frame(3), LiveClock::now()));  // no set 3 will ever form: stop reading
  for (int i = 0; i < 3; ++i) EXPECT_EQ(sync.pop(milliseconds(0))->index, i);
  EXPECT_TRUE(sync.finished());
  EXPECT_FALSE(sync.pop(milliseconds(0)));
  EXPECT_EQ(sync.endReason(), "source 'b' ended after 3 frames");
}

TEST(FrameSync, ByTimestampASetIsEverySourcesNewestFrame) {
  FrameSync sync(2, FrameSync::Match::kTimestamp, 4, true);
  const auto t0 = LiveClock::now();
  EXPECT_TRUE(sync.push(0, 0, frame(10), t0));
  EXPECT_TRUE(sync.push(0, 1, frame(11), t0 + milliseconds(30)));  // a faster camera: its newer frame replaces the older
  EXPECT_FALSE(sync.pop(milliseconds(0)));
  EXPECT_TRUE(sync.push(1, 0, frame(20), t0 + milliseconds(20)));
  const auto set = sync.pop(milliseconds(0));
  ASSERT_TRUE(set);
  EXPECT_EQ(set->index, 0);
  EXPECT_EQ(valueOf(set->images[0]), 11);
  EXPECT_EQ(valueOf(set->images[1]), 20);
  EXPECT_EQ(set->grabbed, t0 + milliseconds(30));
  sync.end(0, 2, "camera unplugged");
  EXPECT_TRUE(sync.finished());
}

TEST(FrameSync, CloseWakesASourceWaitingForRoom) {
  FrameSync sync(1, FrameSync::Match::kIndex, 1, false);
  EXPECT_TRUE(sync.push(0, 0, frame(0), LiveClock::now()));
  std::thread waiting([&] { EXPECT_FALSE(sync.push(0, 1, frame(1), LiveClock::now())); });
  std::this_thread::sleep_for(milliseconds(20));
  sync.close();
  waiting.join();
  EXPECT_TRUE(sync.pop(milliseconds(0)));  // what was queued can still be taken
  EXPECT_TRUE(sync.finished());
}

}  // namespace
}  // namespace pirouette::io
