cmake_minimum_required(VERSION 3.25)
project(pirouette VERSION 0.1.0 DESCRIPTION "Real-time markerless multi-camera 3-D body tracking" LANGUAGES CXX)

set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release)
endif()

option(PIROUETTE_BUILD_TESTS "Build the GoogleTest suite" ON)
option(PIROUETTE_BUILD_BENCH "Build the Google Benchmark micro benchmarks" ON)

list(APPEND CMAKE_MODULE_PATH "${CMAKE_CURRENT_SOURCE_DIR}/cmake")
include(PirouetteShaders)
include(PirouetteAssets)

find_package(Threads REQUIRED)
find_package(Eigen3 3.4 REQUIRED NO_MODULE)
find_package(CLI11 REQUIRED)
find_package(nlohmann_json 3 REQUIRED)
find_package(fmt REQUIRED)
find_package(spdlog REQUIRED)
find_package(Vulkan REQUIRED COMPONENTS glslangValidator)
find_package(OpenCV 4 REQUIRED COMPONENTS core imgproc imgcodecs calib3d videoio)
find_package(tomlplusplus 3 REQUIRED)

add_compile_options(-Wall -Wextra -Wpedantic)

# --- pirouette_core: everything that is not Vulkan ------------------------------------------
pirouette_embed_assets(pirouette_assets
  BASE_DIR "${CMAKE_CURRENT_SOURCE_DIR}/assets"
  FILES body/default.body skeletons/cmu-daz.skeleton skeletons/cmu-motionbuilder.skeleton
        choreography/plie.phrase choreography/tendu.phrase choreography/port_de_bras.phrase
        choreography/arabesque.phrase choreography/pirouette.phrase choreography/jump.phrase
        choreography/walk.phrase choreography/turn.phrase choreography/reach.phrase choreography/wave.phrase
        choreography/test.phrase
        skeletons/pirouette.skeleton
        rigs/paper4.rig rigs/ring8.rig studio/subject.surfaces)

add_library(pirouette_core STATIC
  host/core/error.cc
  host/core/gaussian.cc
  host/core/log.cc
  host/core/parallel.cc
  host/core/progress.cc
  host/core/text_lines.cc
  host/core/tree.cc
  host/body/body_model.cc
  host/body/bvh.cc
  host/body/choreography.cc
  host/body/kinematics.cc
  host/body/point_fit.cc
  host/body/retarget.cc
  host/body/skeleton_map.cc
  host/body/take_table.cc
  host/motion/features.cc
  host/motion/mixture.cc
  host/motion/motion_model.cc
  host/motion/synthesis.cc
  host/motion/vlmm.cc
)
target_include_directories(pirouette_core PUBLIC "${CMAKE_CURRENT_SOURCE_DIR}/host"
                                                 "${CMAKE_CURRENT_SOURCE_DIR}")
target_link_libraries(pirouette_core PUBLIC Eigen3::Eigen fmt::fmt spdlog::spdlog Threads::Threads PRIVATE pirouette_assets)
target_compile_definitions(pirouette_core PUBLIC PIROUETTE_VERSION="${PROJECT_VERSION}")

# --- pirouette_vision: cameras, calibration and the synthetic studio (OpenCV, no Vulkan) ---
add_library(pirouette_vision STATIC
  host/vision/appearance.cc
  host/vision/background.cc
  host/vision/camera.cc
  host/vision/draw.cc
  host/io/frame_sync.cc
  host/io/live_source.cc
  host/io/pose_stream.cc
  host/io/rig.cc
  host/io/render_sequence.cc
  host/io/report.cc
  host/io/sequence.cc
  host/io/studio.cc
  host/io/track_output.cc
  host/io/trc.cc
)
target_link_libraries(pirouette_vision PUBLIC pirouette_core ${OpenCV_LIBS} PRIVATE pirouette_assets nlohmann_json::nlohmann_json
                      tomlplusplus::tomlplusplus)
target_include_directories(pirouette_vision SYSTEM PUBLIC ${OpenCV_INCLUDE_DIRS})
# io/track_output.h hands run provenance over as JSON.
target_link_libraries(pirouette_vision PUBLIC nlohmann_json::nlohmann_json)

# --- pirouette_compute: the Vulkan layer, the compute passes and their CPU references -------
pirouette_add_shaders(pirouette_shaders
  SOURCES shaders/particle_kl.comp shaders/particle_pose_kl.comp shaders/carve.comp shaders/carve_finest.comp shaders/carve_classify.comp shaders/blob_em_expect.comp shaders/blob_em_accumulate.comp shaders/blob_em_update.comp
  INCLUDE_DIRS "${CMAKE_CURRENT_SOURCE_DIR}")

add_library(pirouette_compute STATIC
  host/gpu/backend.cc
  host/gpu/buffer.cc
  host/gpu/command_batch.cc
  host/gpu/compute_pipeline.cc
  host/gpu/context.cc
  host/gpu/devices.cc
  host/gpu/instance.cc
  pipelines/blob_em/blob_em.cc
  pipelines/blob_em/blob_em_cpu.cc
  pipelines/blob_em/blob_em_vulkan.cc
  pipelines/carve/carve.cc
  pipelines/carve/carve_cpu.cc
  pipelines/carve/carve_vulkan.cc
  pipelines/carve/observe.cc
  pipelines/particle_kl/particle_kl.cc
  pipelines/particle_kl/particle_kl_cpu.cc
  pipelines/particle_kl/particle_kl_vulkan.cc
  pipelines/particle_kl/random_batch.cc
)
target_link_libraries(pirouette_compute PUBLIC pirouette_core pirouette_vision PRIVATE pirouette_shaders Vulkan::Headers ${CMAKE_DL_LIBS})
# The loader is opened at run time (dlopen), so a machine without Vulkan still runs the CPU path.
target_compile_definitions(pirouette_compute PRIVATE VULKAN_HPP_ENABLE_DYNAMIC_LOADER_TOOL=0
                                                     VULKAN_HPP_NO_SPACESHIP_OPERATOR)

# --- pirouette_tracking: particle filters, the per-frame tracker (no Vulkan header) ---------
add_library(pirouette_tracking STATIC
  host/tracking/blob_observer.cc
  host/tracking/pose_refiner.cc
  host/tracking/propagation.cc
  host/tracking/resample.cc
  host/tracking/tracker.cc
  host/tracking/voxel_summary.cc
)
target_link_libraries(pirouette_tracking PUBLIC pirouette_compute pirouette_vision pirouette_core)

# --- pirouette_viewer: the viewer's picture, composed on the CPU (no window) -----------------
add_library(pirouette_viewer STATIC
  host/app/viewer/recording.cc
  host/app/viewer/scene.cc
)
target_link_libraries(pirouette_viewer PUBLIC pirouette_compute pirouette_vision PRIVATE nlohmann_json::nlohmann_json)

# --- pirouette_viewer_window: the GLFW window (optional: without GLFW, `view` still writes
# snapshots and overlay videos) ---------------------------------------------------------------
find_package(glfw3 3.3 QUIET)
find_package(OpenGL QUIET COMPONENTS OpenGL)
if(glfw3_FOUND AND TARGET OpenGL::GL)
  add_library(pirouette_viewer_window STATIC host/app/viewer/window.cc)
  target_link_libraries(pirouette_viewer_window PUBLIC pirouette_viewer PRIVATE glfw OpenGL::GL)
  target_compile_definitions(pirouette_viewer_window PUBLIC PIROUETTE_HAVE_GLFW)
  set(PIROUETTE_VIEWER_LIBS pirouette_viewer_window)
else()
  message(STATUS "GLFW 3.3 or OpenGL not found (libglfw3-dev): `pirouette view` without a window")
  set(PIROUETTE_VIEWER_LIBS pirouette_viewer)
endif()

# --- the command line -----------------------------------------------------------------------
add_executable(pirouette
  host/app/main.cc
  host/app/cmd_bench.cc
  host/app/cmd_blobs.cc
  host/app/cmd_bench_blobs.cc
  host/app/cmd_bench_track.cc
  host/app/cmd_bench_render.cc
  host/app/bvh_input.cc
  host/app/cmd_bvh.cc
  host/app/cmd_choreo.cc
  host/app/cmd_render.cc
  host/app/cmd_hull.cc
  host/app/cmd_learn.cc
  host/app/cmd_synth.cc
  host/app/cmd_demo.cc
  host/app/cmd_devices.cc
  host/app/cmd_eval.cc
  host/app/cmd_track.cc
  host/app/cmd_compare.cc
  host/app/cmd_export.cc
  host/app/cmd_view.cc
  host/app/frame_range.cc
  host/app/track_session.cc
)
target_link_libraries(pirouette PRIVATE pirouette_tracking pirouette_compute pirouette_vision CLI11::CLI11 nlohmann_json::nlohmann_json)
target_link_libraries(pirouette PRIVATE ${PIROUETTE_VIEWER_LIBS})
set_target_properties(pirouette PROPERTIES RUNTIME_OUTPUT_DIRECTORY "${CMAKE_BINARY_DIR}")

if(PIROUETTE_BUILD_TESTS)
  enable_testing()
  add_subdirectory(tests)
endif()
if(PIROUETTE_BUILD_BENCH)
  add_subdirectory(bench)
endif()
