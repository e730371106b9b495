#pragma once
#include <string_view>

namespace pirouette {

// A file of assets/ built into the binary (cmake/PirouetteAssets.cmake), by its path relative
// to assets/, e.g. "body/default.body". Throws Error when there is no such asset.
std::string_view embeddedAsset(std::string_view path);

}  // namespace pirouette
