find_package(benchmark REQUIRED)

add_executable(pirouette_micro micro_kl.cc micro_propagate.cc micro_refine.cc)
target_link_libraries(pirouette_micro PRIVATE pirouette_compute pirouette_tracking benchmark::benchmark)
# tests/support/body_voxels.h: the voxels the refiner's tests draw, header-only.
target_include_directories(pirouette_micro PRIVATE "${PROJECT_SOURCE_DIR}/tests")
target_compile_definitions(pirouette_micro PRIVATE VULKAN_HPP_ENABLE_DYNAMIC_LOADER_TOOL=0)
set_target_properties(pirouette_micro PROPERTIES RUNTIME_OUTPUT_DIRECTORY "${CMAKE_BINARY_DIR}")
