#pragma once
// The one exception type for failures the user can act on. The CLI prints what() on one line
// and exits non-zero; where the problem has a place in a file, the message starts with
// `file:line: `.
#include <stdexcept>
#include <string>

#include <fmt/format.h>

namespace pirouette {

class Error : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

// Bad input at a known place in a text file: "path:line: what is wrong".
Error fileError(const std::string& path, int line, const std::string& what);

}  // namespace pirouette
