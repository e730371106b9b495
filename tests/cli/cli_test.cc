// The command line as a user meets it: the built binary run as a subprocess.
#include <fstream>

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include "body/body_model.h"
#include "support/run_cli.h"

namespace pirouette {
namespace {

using testing::runCli;

// Hides every Vulkan driver from the loader: the machine then has no Vulkan device.
constexpr const char* kNoDevice = "VK_ICD_FILENAMES=/nonexistent/icd.json";

int lineCount(const std::string& text) { return static_cast<int>(std::count(text.begin(), text.end(), '\n')); }

TEST(Cli, HelpAndVersion) {
  const auto help = runCli("--help");
  EXPECT_EQ(help.exit_code, 0);
  for (const char* command : {"devices", "demo", "bench"}) EXPECT_NE(help.out.find(command), std::string::npos);
  const auto version = runCli("--version");
  EXPECT_EQ(version.exit_code, 0);
  EXPECT_EQ(version.out.rfind("pirouette ", 0), 0u) << version.out;
}

TEST(Cli, UsageErrorsAreOneLineAndExitTwo) {
  for (const char* args : {"--frobnicate", "", "--backend cuda demo", "bench kl --particles abc",
                           "bench kl --particles 0", "bench", "demo --blobs -3"}) {
    const auto result = runCli(args);
    EXPECT_EQ(result.exit_code, 2) << "pirouette " << args << "\n" << result.err;
    EXPECT_EQ(lineCount(result.err), 1) << "pirouette " << args << "\n" << result.err;
  }
}

TEST(Cli, DevicesListsLavapipeAndMarksTheChoice) {
  const auto result = runCli("devices");
  ASSERT_EQ(result.exit_code, 0) << result.err;
  EXPECT_NE(result.out.find("llvmpipe"), std::string::npos) << result.out;
  EXPECT_EQ(result.out.find('*'), 0u) << result.out;  // one device here: the first line is the chosen one
}

TEST(Cli, BenchKlJsonHasBothBackends) {
  const auto result = runCli("bench kl --json --seconds 0.05 --particles 1000 --blobs 30");
  ASSERT_EQ(result.exit_code, 0) << result.err;
  const auto report = nlohmann::json::parse(result.out);
  EXPECT_EQ(report["particles"], 1000);
  EXPECT_EQ(report["blobs"], 30);
  EXPECT_GT(report["cpu"]["particles_per_s"].get<double>(), 0.0);
  EXPECT_GT(report["vulkan"]["particles_per_s"].get<double>(), 0.0);
  EXPECT_LT(report["vulkan"]["max_relative_difference_vs_cpu"].get<double>(), 1e-4);
}

TEST(Cli, BenchKlPosedTimesTheTrackersBatch) {
  const auto result = runCli("bench kl --posed --json --seconds 0.05 --particles 500");
  ASSERT_EQ(result.exit_code, 0) << result.err;
  const auto report = nlohmann::json::parse(result.out);
  EXPECT_EQ(report["batch"], "posed");
  EXPECT_EQ(report["blobs"], body::BodyModel::builtin().blobs().size());
  EXPECT_GT(report["vulkan"]["particles_per_s"].get<double>(), 0.0);
  EXPECT_LT(report["vulkan"]["max_relative_difference_vs_cpu"].get<double>(), 1e-4);
}

TEST(Cli, DemoRunsCleanUnderTheValidationLayer) {
  const auto result = runCli("demo", "PIROUETTE_VALIDATION=1");
  EXPECT_EQ(result.exit_code, 0) << result.err;
  EXPECT_NE(result.out.find("backend  vulkan"), std::string::npos) << result.out;
  EXPECT_EQ(result.err.find("validation"), std::string::npos) << result.err;
}

TEST(Cli, WithoutADeviceAutoSaysSoOnceAndRunsOnTheCpu) {
  const auto result = runCli("demo --particles 200", kNoDevice);
  EXPECT_EQ(result.exit_code, 0) << result.err;
  EXPECT_EQ(lineCount(result.err), 1) << result.err;
  EXPECT_NE(result.err.find("CPU reference"), std::string::npos) << result.err;
  EXPECT_NE(result.out.find("backend  cpu"), std::string::npos) << result.out;
}

TEST(Cli, WithoutALoaderAutoFallsBackToo) {
  const auto result = runCli("demo --particles 200", "PIROUETTE_VULKAN_LOADER=/nonexistent/libvulkan.so.1");
  EXPECT_EQ(result.exit_code, 0) << result.err;
  EXPECT_NE(result.err.find("no Vulkan loader"), std::string::npos) << result.err;
  EXPECT_NE(result.out.find("backend  cpu"), std::string::npos) << result.out;
}

TEST(Cli, BackendVulkanWithoutADeviceFailsClearly) {
  const auto result = runCli("--backend vulkan demo", kNoDevice);
  EXPECT_EQ(result.exit_code, 1);
  EXPECT_NE(result.err.find("--backend vulkan"), std::string::npos) << result.err;
  EXPECT_TRUE(result.out.empty()) << result.out;
}

TEST(Cli, BenchWithoutADeviceReportsVulkanUnavailable) {
  const auto result = runCli("bench kl --json --seconds 0.01 --particles 100", kNoDevice);
  ASSERT_EQ(result.exit_code, 0) << result.err;
  const auto report = nlohmann::json::parse(result.out);
  EXPECT_TRUE(report["vulkan"].contains("unavailable"));
  EXPECT_GT(report["cpu"]["particles_per_s"].get<double>(), 0.0);
}

}  // namespace
}  // namespace pirouette

namespace pirouette {
namespace {

using testing::runCli;

const std::string kTestData = std::string(PIROUETTE_SOURCE_DIR) + "/tests/data/bvh/";

TEST(CliBvh, InfoDescribesTheFile) {
  const auto result = runCli("bvh info " + kTestData + "cmu_motionbuilder_by_hand.bvh");
  ASSERT_EQ(result.exit_code, 0) << result.err;
  EXPECT_NE(result.out.find("convention   cmu-motionbuilder"), std::string::npos) << result.out;
  EXPECT_NE(result.out.find("frames       3"), std::string::npos) << result.out;
}

TEST(CliBvh, RetargetWritesTheModelsMotionAndASummary) {
  const auto dir = std::filesystem::temp_directory_path() / ("pirouette_retarget_" + std::to_string(::getpid()));
  std::filesystem::create_directories(dir);
  const auto out = dir / "out.bvh";
  const auto result = runCli("bvh retarget " + kTestData + "cmu_motionbuilder_by_hand.bvh -o " + out.string() + " --csv " +
                             (dir / "joints.csv").string() + " --residuals " + (dir / "residuals.csv").string());
  ASSERT_EQ(result.exit_code, 0) << result.err;
  EXPECT_NE(result.out.find("residual_mm mean=0.00 p95=0.00 max=0.00"), std::string::npos) << result.out;
  // The output is itself a readable BVH of the model's skeleton.
  const auto again = runCli("bvh info " + out.string());
  EXPECT_EQ(again.exit_code, 0) << again.err;
  EXPECT_NE(again.out.find("convention   pirouette"), std::string::npos) << again.out;
  EXPECT_NE(readTextFile(dir / "joints.csv").find("frame,joint,x,y,z\n0,pelvis,"), std::string::npos);
  std::filesystem::remove_all(dir);
}

TEST(CliBvh, MalformedInputFailsWithFileLineAndWritesNothing) {
  const auto dir = std::filesystem::temp_directory_path() / ("pirouette_bad_" + std::to_string(::getpid()));
  std::filesystem::create_directories(dir);
  const auto bad = dir / "bad.bvh";
  std::ofstream(bad) << "HIERARCHY\nROOT hip\n{\nOFFSET 0 0 zero\n";
  const auto out = dir / "out.bvh";
  const auto result = runCli("bvh retarget " + bad.string() + " -o " + out.string());
  EXPECT_EQ(result.exit_code, 1);
  EXPECT_NE(result.err.find(bad.string() + ":4: expected an OFFSET coordinate, found 'zero'"), std::string::npos)
      << result.err;
  EXPECT_FALSE(std::filesystem::exists(out));
  std::filesystem::remove_all(dir);
}

TEST(CliRender, RendersASequenceAndEndsWithASummary) {
  const auto dir = std::filesystem::temp_directory_path() / ("pirouette_render_cli_" + std::to_string(::getpid()));
  std::filesystem::remove_all(dir);
  const auto seq = dir / "seq";
  const auto result = runCli("render --motion " + kTestData + "cmu_motionbuilder_by_hand.bvh -o " + seq.string() +
                             " --size 96x72 --cameras 2 --background-frames 2 --fps 60");
  ASSERT_EQ(result.exit_code, 0) << result.err;
  EXPECT_NE(result.out.find("render frames="), std::string::npos) << result.out;
  EXPECT_NE(result.out.find(" cameras=2 size=96x72 "), std::string::npos) << result.out;
  for (const char* file : {"intri.yml", "extri.yml", "meta.json", "preview.png", "groundtruth/joints3d.csv",
                           "images/c0/000000.png", "background/c1/000001.png", "groundtruth/masks/c1/000000.png"})
    EXPECT_TRUE(std::filesystem::exists(seq / file)) << file;
  // A second run into the same folder is refused, and leaves it as it was.
  const auto again = runCli("render --motion " + kTestData + "cmu_motionbuilder_by_hand.bvh -o " + seq.string());
  EXPECT_EQ(again.exit_code, 1);
  EXPECT_NE(again.err.find("exists and is not empty (use --force"), std::string::npos) << again.err;
  EXPECT_TRUE(std::filesystem::exists(seq / "meta.json"));
  std::filesystem::remove_all(dir);
}

TEST(CliRender, BadInputsAreClearErrors) {
  const auto dir = std::filesystem::temp_directory_path() / ("pirouette_render_bad_" + std::to_string(::getpid()));
  std::filesystem::create_directories(dir);
  const std::string motion = " --motion " + kTestData + "cmu_motionbuilder_by_hand.bvh -o " + (dir / "seq").string();
  std::ofstream(dir / "bad.bvh") << "HIERARCHY\nROOT hip\n{\nOFFSET 0 0 zero\n";
  std::ofstream(dir / "empty.rig") << "pirouette-rig 1\nsize 320 240\n";
  const std::pair<std::string, std::string> cases[] = {
      {"render --motion " + (dir / "bad.bvh").string() + " -o " + (dir / "seq").string(), "bad.bvh:4:"},
      {"render" + motion + " --rig " + (dir / "empty.rig").string(), "the rig has no cameras"},
      {"render" + motion + " --size 0x0", "image size 0x0"},
      {"render" + motion + " --size 40000x30000", "image size 40000x30000"},
      {"render" + motion + " --size big", "expected WIDTHxHEIGHT"},
      {"render" + motion + " --frames 9:3", "expected A:B"},
      {"render" + motion + " --rig nowhere", "no rig 'nowhere'"},
  };
  for (const auto& [args, message] : cases) {
    const auto result = runCli(args);
    EXPECT_EQ(result.exit_code, 1) << args << "\n" << result.err;
    EXPECT_NE(result.err.find(message), std::string::npos) << args << "\n" << result.err;
    EXPECT_EQ(lineCount(result.err), 1) << result.err;
  }
  EXPECT_FALSE(std::filesystem::exists(dir / "seq"));
  std::filesystem::remove_all(dir);
}

TEST(CliHull, CarvesARenderedFrameIntoAPly) {
  const auto dir = std::filesystem::temp_directory_path() / ("pirouette_hull_cli_" + std::to_string(::getpid()));
  std::filesystem::remove_all(dir);
  const auto seq = dir / "seq";
  ASSERT_EQ(runCli("render --motion " + kTestData + "cmu_motionbuilder_by_hand.bvh -o " + seq.string() +
                   " --size 160x120 --background-frames 3")
                .exit_code,
            0);
  const auto ply = dir / "hull.ply";
  const auto result = runCli("hull " + seq.string() + " --frame 1 --voxel 0.04 -o " + ply.string() + " --overlay " +
                             (dir / "hull.png").string() + " --backend cpu");  // a global option after the subcommand
  ASSERT_EQ(result.exit_code, 0) << result.err;
  EXPECT_NE(result.out.find("hull frame=1 voxels="), std::string::npos) << result.out;
  EXPECT_NE(result.out.find("backend=cpu"), std::string::npos) << result.out;
  const std::string header = readTextFile(ply).substr(0, 200);
  EXPECT_EQ(header.rfind("ply\nformat binary_little_endian 1.0\n", 0), 0u) << header;
  EXPECT_EQ(header.find("element vertex 0\n"), std::string::npos) << "an empty hull";
  EXPECT_TRUE(std::filesystem::exists(dir / "hull.png"));
  // bench hull: both backends in one report, the same hull (up to ties), the device time split
  // by dispatch.
  const auto bench = runCli("bench hull " + seq.string() + " --frame 1 --voxel 0.04 --seconds 0.05 --json");
  ASSERT_EQ(bench.exit_code, 0) << bench.err;
  const auto report = nlohmann::json::parse(bench.out);
  const auto& vulkan = report["vulkan"];
  EXPECT_GT(report["cpu"]["median_ms"].get<double>(), 0.0);
  EXPECT_GT(vulkan["device_ms"].get<double>(), 0.0);
  EXPECT_NEAR(vulkan["voxels"].get<double>(), report["cpu"]["voxels"].get<double>(), 0.01 * report["cpu"]["voxels"].get<double>());
  const auto& dispatches = vulkan["device_ms_per_dispatch"];
  EXPECT_EQ(dispatches.size(), vulkan["dispatches_per_frame"].get<std::size_t>()) << dispatches.dump();
  for (const std::string& name : {std::string("classify"), std::string("sum columns"), std::string("level 0"),
                                 "level " + std::to_string(report["levels"].get<int>())})
    EXPECT_TRUE(dispatches.contains(name)) << name << " in " << dispatches.dump();
  const auto bad = runCli("hull " + seq.string() + " --frame 99 -o " + ply.string());
  EXPECT_EQ(bad.exit_code, 1);
  EXPECT_NE(bad.err.find("frame 99: the sequence has frames 0.."), std::string::npos) << bad.err;
  std::filesystem::remove_all(dir);
}

}  // namespace
}  // namespace pirouette
