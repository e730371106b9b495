#include "core/error.h"

namespace pirouette {

Error fileError(const std::string& path, int line, const std::string& what) {
  return Error(fmt::format("{}:{}: {}", path, line, what));
}

}  // namespace pirouette
