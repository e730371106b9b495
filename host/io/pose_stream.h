#pragma once
// Poses out while a live run goes on: the lines of track.jsonl, as they are written, on stdout
// or to every client of a local TCP server. A consumer never holds the tracker up: a client
// that goes away or cannot keep up is dropped (said once), and the run goes on.
#include <memory>
#include <string>
#include <vector>

namespace pirouette::io {

class PoseStream {
 public:
  // "-" (stdout) or "tcp://HOST:PORT" (a server on that local address; any number of
  // clients, each getting the lines from when it connected). Throws Error for anything else or
  // an address that cannot be listened on. Ignores SIGPIPE for the process: a consumer that
  // disconnects is an error on the write, not a signal that kills the tracker.
  static std::unique_ptr<PoseStream> open(const std::string& target);
  virtual ~PoseStream() = default;

  virtual void send(const std::string& line) = 0;  // one line, without its '\n'
  virtual std::string describe() const = 0;
};

}  // namespace pirouette::io
