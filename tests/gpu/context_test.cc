#include "gpu/context.h"

#include <gtest/gtest.h>

#include "gpu/backend.h"
#include "gpu/buffer.h"
#include "gpu/devices.h"
#include "support/parity.h"

namespace pirouette::gpu {
namespace {

TEST(Devices, ListsAUsableDeviceAndMarksExactlyOne) {
  const auto devices = listDevices({});
  ASSERT_FALSE(devices.empty());
  EXPECT_EQ(std::count_if(devices.begin(), devices.end(), [](const DeviceInfo& d) { return d.chosen; }), 1);
  for (const DeviceInfo& d : devices) {
    EXPECT_FALSE(d.name.empty());
    if (d.chosen) {
      EXPECT_TRUE(d.usable);
    }
  }
}

TEST(Devices, SelectsByIndexAndByNameAndRejectsWhatMatchesNothing) {
  const auto devices = listDevices({});
  ASSERT_FALSE(devices.empty());
  const DeviceInfo& first = devices.front();
  ContextOptions by_index;
  by_index.device = std::to_string(first.index);
  EXPECT_EQ(Context(by_index).info().name, first.name);

  ContextOptions by_name;
  by_name.device = first.name.substr(0, 4);  // case-insensitive part of the name
  std::transform(by_name.device.begin(), by_name.device.end(), by_name.device.begin(), ::toupper);
  EXPECT_NO_THROW(Context{by_name});

  ContextOptions nothing;
  nothing.device = "no-such-device-anywhere";
  EXPECT_THROW(Context{nothing}, Error);
}

TEST(Devices, AMissingLoaderIsUnavailableNotACrash) {
  ContextOptions options;
  options.loader = "/nonexistent/libvulkan.so.1";
  EXPECT_THROW(listDevices(options), Unavailable);
  EXPECT_THROW(Backend::open(BackendKind::kVulkan, options), Unavailable);
  const Backend fallback = Backend::open(BackendKind::kAuto, options);
  EXPECT_FALSE(fallback.isVulkan());
  EXPECT_NE(fallback.describe().find("cpu"), std::string::npos);
}

using ValidationTest = testing::VulkanTest;

TEST_F(ValidationTest, TheLayerReportsMisuseSoParityTestsWouldCatchIt) {
  // A buffer of size 0 breaks VUID-VkBufferCreateInfo-size-00912: the messenger must count
  // it, or every "no validation errors" check would pass vacuously.
  ASSERT_TRUE(context().validationEnabled());
  const VkBufferCreateInfo info{VK_STRUCTURE_TYPE_BUFFER_CREATE_INFO, nullptr, 0, 0,
                                VK_BUFFER_USAGE_STORAGE_BUFFER_BIT, VK_SHARING_MODE_EXCLUSIVE, 0, nullptr};
  VkBuffer buffer = VK_NULL_HANDLE;
  const auto& device = context().device();
  device.getDispatcher()->vkCreateBuffer(*device, &info, nullptr, &buffer);
  if (buffer != VK_NULL_HANDLE) device.getDispatcher()->vkDestroyBuffer(*device, buffer, nullptr);
  EXPECT_GE(context().validationErrorCount(), 1u);
  EXPECT_FALSE(context().takeValidationMessages().empty());  // and clears them for TearDown
}

TEST_F(ValidationTest, BuffersAreMappedAndKeepWhatIsWritten) {
  Buffer buffer(context(), 1024 * sizeof(float), BufferRole::kInput);
  auto view = buffer.view<float>(1024);
  for (std::size_t i = 0; i < view.size(); ++i) view[i] = static_cast<float>(i);
  EXPECT_EQ(buffer.view<float>(1024)[1023], 1023.0f);
  EXPECT_THROW(buffer.view<float>(1025), Error);
}

TEST(Backend, ParsesItsNames) {
  EXPECT_EQ(parseBackendKind("auto"), BackendKind::kAuto);
  EXPECT_EQ(parseBackendKind("cpu"), BackendKind::kCpu);
  EXPECT_EQ(parseBackendKind("vulkan"), BackendKind::kVulkan);
  EXPECT_THROW(parseBackendKind("cuda"), Error);
}

}  // namespace
}  // namespace pirouette::gpu
