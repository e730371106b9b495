#pragma once
// The message of the pirouette::Error an action throws, or "" when it throws none.
#include <string>

#include "core/error.h"

namespace pirouette::testing {

template <typename Action>
std::string errorOf(Action&& action) {
  try {
    action();
  } catch (const Error& e) {
    return e.what();
  }
  return "";
}

}  // namespace pirouette::testing
