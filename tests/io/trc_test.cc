// The TRC writer on its own: the header OpenSim reads (rate, counts, units, the marker names over
// their X/Y/Z columns), OpenSim's Y-up axes, TRC's 1-based frame numbers, and the inputs it refuses.
#include "io/trc.h"

#include <sstream>

#include <gtest/gtest.h>

#include "core/error.h"
#include "support/error_of.h"

namespace pirouette::io {
namespace {

using testing::errorOf;

std::vector<std::string> lines(const std::string& text) {
  std::vector<std::string> out;
  std::istringstream in(text);
  for (std::string line; std::getline(in, line);) out.push_back(line);
  return out;
}

TEST(Trc, HeaderAxesAndFrameNumbers) {
  const std::string text = formatTrc("run.trc", 25, {"pelvis", "head.end"},
                                     {{4, {{1, 2, 3}, {0.5, -0.25, 1.75}}}, {6, {{1.5, 2, 3}, {0, 0, 0}}}});
  const auto rows = lines(text);
  ASSERT_EQ(rows.size(), 8u);
  EXPECT_EQ(rows[0], "PathFileType\t4\t(X/Y/Z)\trun.trc");
  EXPECT_EQ(rows[1], "DataRate\tCameraRate\tNumFrames\tNumMarkers\tUnits\tOrigDataRate\tOrigDataStartFrame\tOrigNumFrames");
  EXPECT_EQ(rows[2], "25\t25\t2\t2\tm\t25\t5\t2");
  EXPECT_EQ(rows[3], "Frame#\tTime\tpelvis\t\t\thead.end\t\t");
  EXPECT_EQ(rows[4], "\t\tX1\tY1\tZ1\tX2\tY2\tZ2");
  EXPECT_EQ(rows[5], "");
  // World (x, y, z) with Z up → TRC (y, z, x) with Y up; frame 4 is TRC frame 5 at 4/25 s.
  EXPECT_EQ(rows[6], "5\t0.160000\t2.000000\t3.000000\t1.000000\t-0.250000\t1.750000\t0.500000");
  EXPECT_EQ(rows[7].substr(0, 11), "7\t0.240000\t");
}

TEST(Trc, RefusesWhatItCannotWrite) {
  const std::vector<std::string> markers{"a", "b"};
  EXPECT_NE(errorOf([&] { formatTrc("x.trc", 30, markers, {{0, {{0, 0, 0}}}}); }).find("frame 0 has 1 points for 2 markers"),
            std::string::npos);
  EXPECT_NE(errorOf([&] { formatTrc("x.trc", 30, markers, {{3, {{0, 0, 0}, {0, 0, 0}}}, {3, {{0, 0, 0}, {0, 0, 0}}}}); })
                .find("frame 3 after frame 3"),
            std::string::npos);
  EXPECT_NE(errorOf([&] { formatTrc("x.trc", 30, markers, {{0, {{0, 0, NAN}, {0, 0, 0}}}}); }).find("not finite"), std::string::npos);
  EXPECT_NE(errorOf([&] { formatTrc("x.trc", 0, markers, {}); }).find("not positive"), std::string::npos);
  EXPECT_NE(errorOf([&] { formatTrc("x.trc", 30, {"a\tb"}, {}); }).find("tab"), std::string::npos);
  JointTable table;
  table.names = {"a", "b"};
  table.frames[0] = {{"a", Eigen::Vector3d::Zero()}};
  EXPECT_NE(errorOf([&] { trcFrames(table); }).find("frame 0 has no joint 'b'"), std::string::npos);
}

}  // namespace
}  // namespace pirouette::io
