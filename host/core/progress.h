#pragma once
// A one-line progress display on stderr for long work ("retarget  1234/2243 frames  55%"),
// redrawn at most every 1 % and only when stderr is a terminal, so logs stay clean.
#include <string>

namespace pirouette {

class Progress {
 public:
  Progress(std::string label, long long total);
  ~Progress();  // ends the line
  void update(long long done);

 private:
  std::string label_;
  long long total_;
  int last_percent_ = -1;
  bool enabled_;
};

}  // namespace pirouette
