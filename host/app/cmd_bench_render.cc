// `pirouette bench render`: the studio's ray caster on this machine — 4 cameras × 320×240 ×
// 1000 frames of the built-in choreography by default — timed apart from PNG encoding. The
// renderer runs on the CPU only (there is no Vulkan twin of it), so this bench has one backend.
#include <memory>
#include <thread>

#include <fmt/format.h>
#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>

#include "app/commands.h"
#include "body/choreography.h"
#include "core/error.h"
#include "core/parallel.h"
#include "core/progress.h"
#include "core/timer.h"
#include "io/render_sequence.h"
#include "io/rig.h"
#include "io/studio.h"

namespace pirouette::app {
namespace {

struct BenchRenderCli {
  int frames = 1000;
  int width = 320, height = 240;
  std::string rig = "paper4";
  int motion_blur = 1;
  int encode_sample = 100;
  bool json = false;
};

void runBenchRender(const GlobalOptions& global, const BenchRenderCli& cli) {
  body::TakeOptions take_options;
  take_options.seed = global.seed;
  take_options.training_seconds = std::max(body::kDefaultTrainingSeconds, cli.frames / take_options.fps + 1.0);
  const body::Take take = body::makeTake("training", take_options);
  if (static_cast<int>(take.poses.size()) < cli.frames) throw Error("the training take is shorter than --frames");
  const std::vector<Eigen::VectorXd> poses(take.poses.begin(), take.poses.begin() + cli.frames);
  const body::BodyModel& model = body::BodyModel::builtin();

  io::Rig rig = io::Rig::load(cli.rig);
  rig.width = cli.width;
  rig.height = cli.height;
  const Stopwatch setup_watch;
  io::StudioOptions studio_options;
  studio_options.seed = global.seed;
  studio_options.motion_blur_samples = cli.motion_blur;
  const auto cameras = io::fitRig(rig, io::captureVolume(model, poses), static_cast<int>(rig.cameras.size()));
  const io::Studio studio(model, io::SubjectSurface::builtin(model), cameras, studio_options);
  const double setup_s = setup_watch.seconds();

  const int camera_count = static_cast<int>(cameras.size());
  std::vector<cv::Mat> sample;  // images kept for the encoding measurement
  const Stopwatch render_watch;
  {
    Progress progress("render", cli.frames);
    constexpr int kBatch = 8;
    std::vector<cv::Mat> batch(static_cast<std::size_t>(kBatch) * camera_count);
    for (int first = 0; first < cli.frames; first += kBatch) {
      const int count = std::min(kBatch, cli.frames - first);
      parallelFor(static_cast<std::size_t>(count) * camera_count, [&](std::size_t begin, std::size_t end) {
        for (std::size_t item = begin; item < end; ++item) {
          const int frame = first + static_cast<int>(item) / camera_count;
          std::vector<Eigen::VectorXd> subframes(cli.motion_blur, poses[frame]);
          batch[item] = studio.renderFrame(static_cast<int>(item) % camera_count, frame, subframes);
        }
      }, 1);
      for (int i = 0; i < count * camera_count && static_cast<int>(sample.size()) < cli.encode_sample; ++i) sample.push_back(batch[i]);
      progress.update(first + count);
    }
  }
  const double render_s = render_watch.seconds();
  const Stopwatch encode_watch;
  std::vector<std::uint8_t> bytes;
  std::size_t encoded_bytes = 0;
  for (const cv::Mat& image : sample) {
    cv::imencode(".png", image, bytes, {cv::IMWRITE_PNG_COMPRESSION, 1});
    encoded_bytes += bytes.size();
  }
  const double encode_ms = sample.empty() ? 0.0 : encode_watch.seconds() * 1e3 / sample.size();

  const nlohmann::json report = {
      {"bench", "render"},
      {"frames", cli.frames},
      {"cameras", camera_count},
      {"width", cli.width},
      {"height", cli.height},
      {"motion_blur_samples", cli.motion_blur},
      {"threads", cpuThreadCount()},
      {"hardware_threads", std::thread::hardware_concurrency()},
      {"setup_s", setup_s},
      {"render_s", render_s},
      {"render_frames_per_s", cli.frames / render_s},
      {"png_encode_ms_per_image", encode_ms},
      {"png_bytes_per_image", sample.empty() ? 0.0 : double(encoded_bytes) / sample.size()},
      {"encode_sample_images", sample.size()}};
  if (cli.json) {
    fmt::print("{}\n", report.dump());
    return;
  }
  fmt::print("render: {} frames x {} cameras at {}x{} ({} threads, CPU ray casting)\n", cli.frames, camera_count, cli.width,
             cli.height, cpuThreadCount());
  fmt::print("  setup   {:>8.2f} s  (rays and background plates)\n", setup_s);
  fmt::print("  render  {:>8.2f} s  {:>8.1f} frames/s\n", render_s, cli.frames / render_s);
  fmt::print("  png     {:>8.2f} ms per image (one thread, {} images sampled, {:.0f} KB each)\n", encode_ms, sample.size(),
             report["png_bytes_per_image"].get<double>() / 1024);
}

}  // namespace

void addBenchRenderCommand(CLI::App& bench, const GlobalOptions& options) {
  auto cli = std::make_shared<BenchRenderCli>();
  auto* render = bench.add_subcommand("render", "The studio renderer (CPU), on the built-in choreography");
  render->add_option("--frames", cli->frames, "Frames to render")->check(CLI::Range(1, 100000))->capture_default_str();
  render->add_option("--width", cli->width, "Image width")->check(CLI::Range(16, 4096))->capture_default_str();
  render->add_option("--height", cli->height, "Image height")->check(CLI::Range(16, 4096))->capture_default_str();
  render->add_option("--rig", cli->rig, "Camera rig")->capture_default_str();
  render->add_option("--motion-blur", cli->motion_blur, "Sub-frames per frame")->check(CLI::Range(1, 64))->capture_default_str();
  render->add_flag("--json", cli->json, "One JSON object on stdout");
  render->callback([&options, cli] { runBenchRender(options, *cli); });
}

}  // namespace pirouette::app
