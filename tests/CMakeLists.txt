find_package(GTest REQUIRED)
include(GoogleTest)

add_executable(pirouette_tests
  body/bvh_test.cc
  body/choreography_test.cc
  body/kinematics_test.cc
  body/point_fit_test.cc
  body/retarget_test.cc
  core/gaussian_test.cc
  core/parallel_test.cc
  io/studio_test.cc
  io/sequence_test.cc
  io/track_output_test.cc
  io/trc_test.cc
  io/frame_sync_test.cc
  io/pose_stream_test.cc
  io/report_test.cc
  gpu/context_test.cc
  motion/cmu_heldout_test.cc
  motion/mixture_test.cc
  motion/motion_model_test.cc
  motion/vlmm_test.cc
  pipelines/blob_em_test.cc
  pipelines/carve_test.cc
  tracking/blob_observer_test.cc
  tracking/pose_refiner_test.cc
  tracking/propagation_test.cc
  tracking/voxel_summary_test.cc
  vision/appearance_test.cc
  pipelines/particle_kl_test.cc
  vision/camera_test.cc
  cli/cli_test.cc
  cli/blobs_test.cc
  cli/track_test.cc
  cli/live_test.cc
  app/view_test.cc
)
target_include_directories(pirouette_tests PRIVATE "${CMAKE_CURRENT_SOURCE_DIR}")
target_link_libraries(pirouette_tests PRIVATE pirouette_tracking pirouette_compute pirouette_vision GTest::gtest_main nlohmann_json::nlohmann_json)
target_compile_definitions(pirouette_tests PRIVATE
  PIROUETTE_BINARY="$<TARGET_FILE:pirouette>"
  PIROUETTE_SOURCE_DIR="${CMAKE_SOURCE_DIR}"
  VULKAN_HPP_ENABLE_DYNAMIC_LOADER_TOOL=0)
add_dependencies(pirouette_tests pirouette)

gtest_discover_tests(pirouette_tests DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 300)
