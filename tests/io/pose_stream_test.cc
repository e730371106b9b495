// The pose stream's TCP server: clients get the lines sent after they connect; a client that
// hangs up or stops reading is dropped and the sender goes on (no SIGPIPE, no blocking).
#include "io/pose_stream.h"

#include <arpa/inet.h>
#include <netinet/in.h>
#include <sys/socket.h>
#include <unistd.h>

#include <filesystem>
#include <fstream>

#include <gtest/gtest.h>

#include "core/error.h"

namespace pirouette::io {
namespace {

int connectTo(const std::string& server) {
  const int port = std::stoi(server.substr(server.rfind(':') + 1));
  sockaddr_in address{};
  address.sin_family = AF_INET;
  address.sin_port = htons(static_cast<std::uint16_t>(port));
  address.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  const int fd = ::socket(AF_INET, SOCK_STREAM, 0);
  EXPECT_EQ(::connect(fd, reinterpret_cast<sockaddr*>(&address), sizeof address), 0);
  return fd;
}

std::string receive(int fd, std::size_t bytes) {
  std::string text;
  char buffer[256];
  while (text.size() < bytes) {
    const ssize_t n = ::recv(fd, buffer, std::min(sizeof buffer, bytes - text.size()), 0);
    if (n <= 0) break;
    text.append(buffer, static_cast<std::size_t>(n));
  }
  return text;
}

TEST(PoseStream, ClientsGetTheLinesFromWhenTheyConnect) {
  const auto stream = PoseStream::open("tcp://127.0.0.1:0");  // port 0: any free one, named by describe()
  ASSERT_TRUE(stream->describe().starts_with("tcp://127.0.0.1:"));
  const int first = connectTo(stream->describe());
  stream->send("{\"frame\":0}");
  const int second = connectTo(stream->describe());
  stream->send("{\"frame\":1}");
  EXPECT_EQ(receive(first, 24), "{\"frame\":0}\n{\"frame\":1}\n");
  EXPECT_EQ(receive(second, 12), "{\"frame\":1}\n");
  ::close(first);
  ::close(second);
}

TEST(PoseStream, AClientThatHangsUpOrStopsReadingIsDroppedAndTheSenderGoesOn) {
  const auto stream = PoseStream::open("tcp://localhost:0");
  const int leaver = connectTo(stream->describe());
  const int sleeper = connectTo(stream->describe());  // connected, never reads
  stream->send("first");
  ::close(leaver);
  const std::string line(64 * 1024, 'x');
  for (int i = 0; i < 200; ++i) stream->send(line);  // 12.8 MiB: more than a socket buffers and the backlog allowed
  const int late = connectTo(stream->describe());
  stream->send("still here");
  EXPECT_EQ(receive(late, 11), "still here\n");
  ::close(sleeper);
  ::close(late);
}

TEST(PoseStream, BadTargetsAreClearErrors) {
  EXPECT_THROW(PoseStream::open("udp://127.0.0.1:9"), Error);
  EXPECT_THROW(PoseStream::open("tcp://127.0.0.1"), Error);
  EXPECT_THROW(PoseStream::open("tcp://example.org:80"), Error);
  EXPECT_THROW(PoseStream::open("tcp://127.0.0.1:70000"), Error);
  const auto taken = PoseStream::open("tcp://127.0.0.1:0");
  EXPECT_THROW(PoseStream::open(taken->describe()), Error);  // the port is in use
}

}  // namespace
}  // namespace pirouette::io
