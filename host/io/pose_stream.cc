#include "io/pose_stream.h"

#include <arpa/inet.h>
#include <cerrno>
#include <csignal>
#include <cstdio>
#include <cstring>
#include <netinet/in.h>
#include <sys/socket.h>
#include <unistd.h>

#include <charconv>

#include <fmt/format.h>
#include <spdlog/spdlog.h>

#include "core/error.h"

namespace pirouette::io {
namespace {

// What a client may fall behind by before it is dropped: a few seconds of lines.
constexpr std::size_t kMaxClientBacklog = 1 << 20;

class StdoutStream final : public PoseStream {
 public:
  void send(const std::string& line) override {
    if (gone_) return;
    if (std::fwrite(line.data(), 1, line.size(), stdout) != line.size() || std::fputc('\n', stdout) == EOF || std::fflush(stdout) != 0) {
      spdlog::warn("stream: the consumer of stdout went away ({}); the stream stops, tracking goes on", std::strerror(errno));
      gone_ = true;
    }
  }
  std::string describe() const override { return "stdout"; }

 private:
  bool gone_ = false;
};

struct Client {
  int fd = -1;
  std::string name, outbox;
};

class TcpStream final : public PoseStream {
 public:
  TcpStream(const std::string& target, const sockaddr_in& address) {
    listener_ = ::socket(AF_INET, SOCK_STREAM | SOCK_NONBLOCK | SOCK_CLOEXEC, 0);
    if (listener_ < 0) throw Error(fmt::format("stream {}: cannot make a socket: {}", target, std::strerror(errno)));
    const int yes = 1;
    ::setsockopt(listener_, SOL_SOCKET, SO_REUSEADDR, &yes, sizeof yes);
    if (::bind(listener_, reinterpret_cast<const sockaddr*>(&address), sizeof address) != 0 || ::listen(listener_, 16) != 0) {
      const std::string why = std::strerror(errno);
      ::close(listener_);
      throw Error(fmt::format("stream {}: cannot listen there: {}", target, why));
    }
    sockaddr_in bound{};
    socklen_t length = sizeof bound;
    ::getsockname(listener_, reinterpret_cast<sockaddr*>(&bound), &length);
    char host[INET_ADDRSTRLEN] = {};
    ::inet_ntop(AF_INET, &bound.sin_addr, host, sizeof host);
    name_ = fmt::format("tcp://{}:{}", host, ntohs(bound.sin_port));
    spdlog::info("stream: serving pose lines on {}", name_);
  }
  ~TcpStream() override {
    for (const Client& client : clients_) ::close(client.fd);
    ::close(listener_);
  }

  void send(const std::string& line) override {
    acceptWaiting();
    for (std::size_t i = 0; i < clients_.size();) {
      Client& client = clients_[i];
      client.outbox += line;
      client.outbox += '\n';
      if (const std::string why = flush(client); !why.empty()) {
        spdlog::warn("stream: client {} dropped ({}); tracking goes on", client.name, why);
        ::close(client.fd);
        clients_.erase(clients_.begin() + static_cast<long>(i));
      } else {
        ++i;
      }
    }
  }
  std::string describe() const override { return name_; }

 private:
  void acceptWaiting() {
    for (;;) {
      sockaddr_in peer{};
      socklen_t length = sizeof peer;
      const int fd = ::accept4(listener_, reinterpret_cast<sockaddr*>(&peer), &length, SOCK_NONBLOCK | SOCK_CLOEXEC);
      if (fd < 0) return;  // none waiting (EAGAIN), or one that gave up before being accepted
      char host[INET_ADDRSTRLEN] = {};
      ::inet_ntop(AF_INET, &peer.sin_addr, host, sizeof host);
      clients_.push_back({fd, fmt::format("{}:{}", host, ntohs(peer.sin_port)), {}});
      spdlog::info("stream: client {} connected", clients_.back().name);
    }
  }

  // Sends what the socket takes now; "" while the client keeps up, else why it is dropped.
  static std::string flush(Client& client) {
    while (!client.outbox.empty()) {
      const ssize_t sent = ::send(client.fd, client.outbox.data(), client.outbox.size(), MSG_NOSIGNAL | MSG_DONTWAIT);
      if (sent > 0) {
        client.outbox.erase(0, static_cast<std::size_t>(sent));
      } else if (sent < 0 && (errno == EAGAIN || errno == EWOULDBLOCK)) {
        break;
      } else if (sent < 0 && errno == EINTR) {
        continue;
      } else {
        return sent < 0 ? fmt::format("disconnected: {}", std::strerror(errno)) : "disconnected";
      }
    }
    if (client.outbox.size() > kMaxClientBacklog) return fmt::format("more than {} KiB behind: too slow", kMaxClientBacklog >> 10);
    return "";
  }

  int listener_ = -1;
  std::string name_;
  std::vector<Client> clients_;
};

sockaddr_in tcpAddress(const std::string& target) {
  const auto bad = [&](const std::string& why) {
    return Error(fmt::format("stream '{}': {} (expected - or tcp://127.0.0.1:PORT)", target, why));
  };
  const std::string rest = target.substr(6);  // after tcp://
  const std::size_t colon = rest.rfind(':');
  if (colon == std::string::npos) throw bad("no port");
  std::string host = rest.substr(0, colon);
  if (host == "localhost") host = "127.0.0.1";
  sockaddr_in address{};
  address.sin_family = AF_INET;
  if (::inet_pton(AF_INET, host.c_str(), &address.sin_addr) != 1) throw bad(fmt::format("'{}' is not an IPv4 address", host));
  int port = -1;
  const char* digits = rest.data() + colon + 1;
  const auto [end, error] = std::from_chars(digits, rest.data() + rest.size(), port);
  if (error != std::errc() || end != rest.data() + rest.size() || port < 0 || port > 65535) throw bad("the port is not 0..65535");
  address.sin_port = htons(static_cast<std::uint16_t>(port));
  return address;
}

}  // namespace

std::unique_ptr<PoseStream> PoseStream::open(const std::string& target) {
  std::signal(SIGPIPE, SIG_IGN);
  if (target == "-") return std::make_unique<StdoutStream>();
  if (target.starts_with("tcp://")) return std::make_unique<TcpStream>(target, tcpAddress(target));
  throw Error(fmt::format("stream '{}': expected - (stdout) or tcp://127.0.0.1:PORT", target));
}

}  // namespace pirouette::io
