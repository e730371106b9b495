// `pirouette track --live` as a user runs it, with no camera: the studio's images as image folders
// and as MJPG videos, played as fast as the tracker goes (the poses must be offline tracking's)
// or at their frame rate (frame sets drop when the tracker is slower), streamed over TCP,
// interrupted with SIGINT, and fed bad inputs.
#include <arpa/inet.h>
#include <netinet/in.h>
#include <signal.h>
#include <sys/socket.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <filesystem>
#include <fstream>
#include <regex>
#include <thread>

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <opencv2/videoio.hpp>

#include "io/sequence.h"
#include "support/run_cli.h"

namespace pirouette {
namespace {

namespace fs = std::filesystem;
using testing::CliResult;
using testing::runCli;

constexpr int kFrames = 8, kBackgroundFrames = 3;
const std::string kTrack = "--particles 100";  // small: the tests are about the input, not the tracker

std::vector<std::string> lines(const std::string& text) {
  std::vector<std::string> out;
  std::istringstream in(text);
  for (std::string line; std::getline(in, line);)
    if (!line.empty()) out.push_back(line);
  return out;
}

std::vector<nlohmann::json> trackOf(const fs::path& out) {
  std::vector<nlohmann::json> frames;
  for (const std::string& line : lines(readTextFile(out / "track.jsonl"))) frames.push_back(nlohmann::json::parse(line));
  return frames;
}

double summaryValue(const std::string& text, const std::string& key) {
  std::smatch match;
  if (!std::regex_search(text, match, std::regex(key + "=([0-9.]+)"))) return NAN;
  return std::stod(match[1]);
}

// The same frames, poses and joints (timings differ from run to run).
void expectSamePoses(const std::vector<nlohmann::json>& live, const std::vector<nlohmann::json>& offline) {
  ASSERT_EQ(live.size(), offline.size());
  for (std::size_t i = 0; i < live.size(); ++i) {
    EXPECT_EQ(live[i].at("frame"), offline[i].at("frame"));
    EXPECT_EQ(live[i].at("pose"), offline[i].at("pose")) << "frame " << i;
    EXPECT_EQ(live[i].at("joints"), offline[i].at("joints")) << "frame " << i;
  }
}

// A run of the binary left going, to signal or to talk to while it runs.
struct Running {
  pid_t pid = -1;
  fs::path out, err;
  int wait() const {
    int status = 0;
    ::waitpid(pid, &status, 0);
    return WIFEXITED(status) ? WEXITSTATUS(status) : 128 + WTERMSIG(status);
  }
};

Running spawnCli(const std::string& args, const fs::path& logs) {
  Running run{-1, logs / "stdout", logs / "stderr"};
  const std::string command = std::string("exec ") + PIROUETTE_BINARY + " " + args + " >" + run.out.string() + " 2>" + run.err.string();
  run.pid = ::fork();
  if (run.pid == 0) {
    ::execl("/bin/sh", "sh", "-c", command.c_str(), static_cast<char*>(nullptr));
    ::_exit(127);
  }
  return run;
}

int freePort() {
  const int fd = ::socket(AF_INET, SOCK_STREAM, 0);
  sockaddr_in address{};
  address.sin_family = AF_INET;
  address.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  ::bind(fd, reinterpret_cast<sockaddr*>(&address), sizeof address);
  socklen_t length = sizeof address;
  ::getsockname(fd, reinterpret_cast<sockaddr*>(&address), &length);
  ::close(fd);
  return ntohs(address.sin_port);
}

// Connects (retrying while the server starts) and reads until the server closes, or until
// `max_lines` lines when given.
std::vector<std::string> readStream(int port, std::size_t max_lines = SIZE_MAX) {
  sockaddr_in address{};
  address.sin_family = AF_INET;
  address.sin_port = htons(static_cast<std::uint16_t>(port));
  address.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  int fd = -1;
  for (int attempt = 0; attempt < 2000; ++attempt) {
    fd = ::socket(AF_INET, SOCK_STREAM, 0);
    if (::connect(fd, reinterpret_cast<sockaddr*>(&address), sizeof address) == 0) break;
    ::close(fd);
    fd = -1;
    std::this_thread::sleep_for(std::chrono::milliseconds(5));
  }
  std::string text;
  std::vector<std::string> got;
  char buffer[4096];
  while (fd >= 0 && got.size() < max_lines) {
    const ssize_t n = ::recv(fd, buffer, sizeof buffer, 0);
    if (n <= 0) break;
    text.append(buffer, static_cast<std::size_t>(n));
    got = lines(text.substr(0, text.rfind('\n') + 1));
  }
  if (fd >= 0) ::close(fd);
  return got;
}

class CliLive : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    dir_ = fs::temp_directory_path() / ("pirouette_live_cli_" + std::to_string(::getpid()));
    fs::remove_all(dir_);
    fs::create_directories(dir_);
    const std::string d = dir_.string();
    for (const std::string& step :
         {"choreo training --duration 30 -o " + d + "/training.bvh", "learn -o " + d + "/model.motion " + d + "/training.bvh",
          "choreo test -o " + d + "/test.bvh",
          "render --motion " + d + "/test.bvh -o " + d + "/seq --frames 0:" + std::to_string(kFrames) +
              " --background-frames " + std::to_string(kBackgroundFrames)}) {
      const auto result = runCli(step);
      ASSERT_EQ(result.exit_code, 0) << step << "\n" << result.err;
    }
    const io::Sequence seq = io::Sequence::open(dir_ / "seq");
    for (const vision::Camera& camera : seq.cameras()) cameras_.push_back(camera.name);
    makeVideoSequence();
    offline_ = track("track " + d + "/seq", "offline");
  }
  static void TearDownTestSuite() { fs::remove_all(dir_); }

  // seq re-encoded: videos/<cam>.avi (MJPG) beside the same calibration, meta.json and plates.
  static void makeVideoSequence() {
    const fs::path video = dir_ / "video";
    fs::create_directories(video / "videos");
    for (const char* file : {"intri.yml", "extri.yml", "meta.json"}) fs::copy(dir_ / "seq" / file, video / file);
    fs::copy(dir_ / "seq" / "background", video / "background", fs::copy_options::recursive);
    for (const std::string& camera : cameras_) {
      cv::VideoWriter writer((video / "videos" / (camera + ".avi")).string(), cv::VideoWriter::fourcc('M', 'J', 'P', 'G'), 30,
                             cv::Size(320, 240));
      ASSERT_TRUE(writer.isOpened());
      for (int f = 0; f < kFrames; ++f) writer.write(cv::imread((dir_ / "seq" / "images" / camera / cv::format("%06d.png", f)).string()));
    }
  }

  // Runs `track` with the model and the small particle count into dir_/NAME; returns its frames.
  static std::vector<nlohmann::json> track(const std::string& input, const std::string& name, CliResult* result = nullptr) {
    const auto run = runCli(input + " --model " + dir_.string() + "/model.motion " + kTrack + " -o " + (dir_ / name).string());
    if (result) *result = run;
    EXPECT_EQ(run.exit_code, 0) << input << "\n" << run.err;
    return run.exit_code == 0 ? trackOf(dir_ / name) : std::vector<nlohmann::json>{};
  }

  // Every camera's folder (or video) under `root`, in the calibration's order.
  static std::string sources(const fs::path& root, const std::string& suffix = "") {
    std::string list;
    for (const std::string& camera : cameras_) list += " " + (root / (camera + suffix)).string();
    return list;
  }

  static inline fs::path dir_;
  static inline std::vector<std::string> cameras_;
  static inline std::vector<nlohmann::json> offline_;
};

// The background-capture phase: each source's first frames are the empty scene (here the
// studio's plates followed by its frames), learned as offline tracking learns background/.
// Not real time, so no frame set is dropped and the poses are offline tracking's; the stdout
// stream is track.jsonl line for line.
TEST_F(CliLive, OverImageFoldersTracksAsOfflineAfterTheBackgroundPhase) {
  const fs::path folders = dir_ / "folders";
  for (const std::string& camera : cameras_) {
    fs::create_directories(folders / camera);
    for (int b = 0; b < kBackgroundFrames; ++b)
      fs::copy(dir_ / "seq" / "background" / camera / cv::format("%06d.png", b), folders / camera / cv::format("%06d.png", b));
    for (int f = 0; f < kFrames; ++f)
      fs::copy(dir_ / "seq" / "images" / camera / cv::format("%06d.png", f),
               folders / camera / cv::format("%06d.png", kBackgroundFrames + f));
  }
  CliResult run;
  const auto live = track("track --live" + sources(folders) + " --calib " + (dir_ / "seq").string() + " --background-frames " +
                              std::to_string(kBackgroundFrames) + " --no-realtime --stream -",
                          "live_folders", &run);
  expectSamePoses(live, offline_);
  EXPECT_EQ(summaryValue(run.err, "dropped"), 0) << run.err;
  EXPECT_EQ(summaryValue(run.err, "frames"), kFrames) << run.err;
  EXPECT_GE(summaryValue(run.err, "latency_ms_p95"), summaryValue(run.err, "latency_ms_median")) << run.err;
  EXPECT_EQ(lines(run.out), lines(readTextFile(dir_ / "live_folders" / "track.jsonl")));
  for (const char* file : {"joints3d.csv", "poses.bvh", "run.json"}) EXPECT_TRUE(fs::exists(dir_ / "live_folders" / file)) << file;
}

// Videos with their plates given (--background): the poses of offline tracking of the same videos.
TEST_F(CliLive, OverVideosTracksAsOfflineOverTheSameVideos) {
  const std::string video = (dir_ / "video").string();
  const auto offline = track("track " + video, "offline_video");
  const auto live = track("track --live" + sources(dir_ / "video" / "videos", ".avi") + " --calib " + video + " --background " + video +
                              "/background --no-realtime",
                          "live_video");
  expectSamePoses(live, offline);
}

// At 30 fps a tracker throttled to 150 ms a frame sees about one set in five; the others are
// dropped, counted, and missing from track.jsonl's frame numbers.
TEST_F(CliLive, DropsStaleFrameSetsWhenTheTrackerIsSlowerThanRealTime) {
  const std::string video = (dir_ / "video").string();
  CliResult run;
  const auto live = track("track --live" + sources(dir_ / "video" / "videos", ".avi") + " --calib " + video + " --background " + video +
                              "/background --realtime --queue 1 --throttle-ms 150",
                          "live_drops", &run);
  const double dropped = summaryValue(run.out, "dropped");
  EXPECT_GT(dropped, 0) << run.out;
  ASSERT_FALSE(live.empty());
  EXPECT_EQ(summaryValue(run.out, "frames"), live.size()) << run.out;
  // The last set tracked is the last set dropped or not; every one before it is one or the other.
  EXPECT_EQ(live.back().at("frame").get<int>() + 1, static_cast<int>(live.size() + dropped)) << run.out;
  EXPECT_LT(live.size(), static_cast<std::size_t>(kFrames));
  // poses.bvh holds the last pose over the dropped sets: one BVH frame per set from the first tracked.
  const std::string bvh = readTextFile(dir_ / "live_drops" / "poses.bvh");
  const std::size_t at = bvh.find("Frames:");
  ASSERT_NE(at, std::string::npos);
  EXPECT_EQ(std::stoi(bvh.substr(at + 7)), live.back().at("frame").get<int>() - live.front().at("frame").get<int>() + 1);
}

// Two TCP clients: one reads every line (those of track.jsonl), one hangs up after the first;
// the run goes on to the end regardless.
TEST_F(CliLive, StreamsTrackLinesOverTcpAndOutlivesAClientThatLeaves) {
  const std::string video = (dir_ / "video").string();
  const int port = freePort();
  fs::create_directories(dir_ / "stream_logs");
  const Running run = spawnCli("track --live" + sources(dir_ / "video" / "videos", ".avi") + " --calib " + video + " --background " +
                                   video + "/background --no-realtime --throttle-ms 100 --stream tcp://127.0.0.1:" + std::to_string(port) +
                                   " --model " + dir_.string() + "/model.motion " + kTrack + " -o " + (dir_ / "live_stream").string(),
                               dir_ / "stream_logs");
  std::vector<std::string> early;
  std::thread leaver([&] { early = readStream(port, 1); });
  const std::vector<std::string> all = readStream(port);
  leaver.join();
  ASSERT_EQ(run.wait(), 0) << readTextFile(run.err);
  const std::vector<std::string> written = lines(readTextFile(dir_ / "live_stream" / "track.jsonl"));
  EXPECT_EQ(written.size(), static_cast<std::size_t>(kFrames));
  EXPECT_EQ(all, written);
  ASSERT_EQ(early.size(), 1u);
  EXPECT_EQ(early[0], written[0]);
  EXPECT_NE(readTextFile(run.err).find("dropped (disconnected"), std::string::npos) << readTextFile(run.err);
}

// Ctrl-C mid-run: exit 0, every file written and track.jsonl whole up to its last line.
TEST_F(CliLive, SigintEndsTheRunWithEveryOutputFlushed) {
  const fs::path out = dir_ / "live_sigint";
  fs::create_directories(dir_ / "sigint_logs");
  const Running run = spawnCli("track --live" + sources(dir_ / "seq" / "images") + " --calib " + (dir_ / "seq").string() +
                                   " --background " + (dir_ / "seq" / "background").string() + " --fps 3 --model " + dir_.string() +
                                   "/model.motion " + kTrack + " -o " + out.string(),
                               dir_ / "sigint_logs");
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(60);
  while (std::chrono::steady_clock::now() < deadline &&
         (!fs::exists(out / "track.jsonl") || lines(readTextFile(out / "track.jsonl")).size() < 2))
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  ::kill(run.pid, SIGINT);
  ASSERT_EQ(run.wait(), 0) << readTextFile(run.err);
  const auto frames = trackOf(out);
  EXPECT_GE(frames.size(), 2u);
  EXPECT_LT(frames.size(), static_cast<std::size_t>(kFrames));
  for (const char* file : {"joints3d.csv", "poses.bvh", "run.json"}) EXPECT_TRUE(fs::exists(out / file)) << file;
  EXPECT_TRUE(nlohmann::json::parse(readTextFile(out / "run.json")).at("finished").get<bool>());
  EXPECT_NE(readTextFile(run.err).find("interrupted"), std::string::npos) << readTextFile(run.err);
}

// A source that ends before the others ends the run there, cleanly, and says so. The
// calibration is a bare one (intri.yml and extri.yml only).
TEST_F(CliLive, ASourceThatEndsEarlyEndsTheRunCleanly) {
  const fs::path folders = dir_ / "short", calibration = dir_ / "calibration";
  fs::create_directories(folders);
  fs::create_directories(calibration);
  for (const char* file : {"intri.yml", "extri.yml"}) fs::copy(dir_ / "seq" / file, calibration / file);
  for (const std::string& camera : cameras_) fs::copy(dir_ / "seq" / "images" / camera, folders / camera, fs::copy_options::recursive);
  for (int f = 3; f < kFrames; ++f) fs::remove(folders / cameras_[1] / cv::format("%06d.png", f));
  CliResult run;
  const auto live = track("track --live" + sources(folders) + " --calib " + calibration.string() + " --background " +
                              (dir_ / "seq" / "background").string() + " --no-realtime",
                          "live_short", &run);
  EXPECT_EQ(live.size(), 3u);
  EXPECT_NE(run.err.find("source '" + (folders / cameras_[1]).string() + "' ended after 3 frames"), std::string::npos) << run.err;
}

TEST_F(CliLive, BadInputsAreClearErrors) {
  const std::string d = dir_.string(), seq = d + "/seq", bg = " --background " + seq + "/background";
  const std::string tail = " --model " + d + "/model.motion -o " + d + "/bad";
  const auto expectError = [&](const std::string& args, const std::string& message) {
    const auto run = runCli(args + tail);
    EXPECT_NE(run.exit_code, 0) << args;
    EXPECT_NE(run.err.find(message), std::string::npos) << args << "\n" << run.err;
    EXPECT_FALSE(fs::exists(d + "/bad/track.jsonl")) << args;
  };
  const std::string images = sources(dir_ / "seq" / "images");
  expectError("track --live" + images.substr(0, images.rfind(' ')) + " " + d + "/missing --calib " + seq + bg,
              "source '" + d + "/missing': no such camera device, video file or image folder");
  expectError("track --live" + images.substr(0, images.rfind(' ')) + " /dev/video99 --calib " + seq + bg,
              "source '/dev/video99': cannot open the camera device");
  std::ofstream(d + "/fake.avi") << "not a video";
  expectError("track --live" + images.substr(0, images.rfind(' ')) + " " + d + "/fake.avi --calib " + seq + bg, "source '" + d + "/fake.avi'");
  expectError("track --live" + images.substr(0, images.rfind(' ')) + " --calib " + seq + bg,
              "3 source(s) but the calibration " + seq + " has 4 cameras");
  fs::create_directories(dir_ / "small");
  cv::imwrite((dir_ / "small" / "000000.png").string(), cv::Mat(120, 160, CV_8UC3, cv::Scalar::all(90)));
  expectError("track --live" + images.substr(0, images.rfind(' ')) + " " + d + "/small --calib " + seq + bg,
              "frames are 160x120 but camera '" + cameras_.back() + "'");
  expectError("track --live" + images + " --calib " + d + "/nowhere" + bg, "nowhere");
  expectError("track --live" + images + " --calib " + seq + " --background " + d + "/small", "no folder " + d + "/small/" + cameras_[0]);
  expectError("track --live" + images + " --calib " + seq + bg + " --stream udp://127.0.0.1:1", "expected - (stdout) or tcp://");
  expectError("track --live" + images + " --calib " + seq + bg + " --stream tcp://127.0.0.1:http", "the port is not 0..65535");
  expectError("track --live" + images + bg, "--calib");
  expectError("track " + seq + " --calib " + seq, "applies to --live only");
}

}  // namespace
}  // namespace pirouette
