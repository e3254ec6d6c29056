#include "server/listener.h"

#include <arpa/inet.h>
#include <fcntl.h>
#include <netdb.h>
#include <netinet/in.h>
#include <netinet/tcp.h>
#include <poll.h>
#include <sys/eventfd.h>
#include <sys/socket.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <chrono>
#include <cstring>
#include <utility>

#include <spdlog/spdlog.h>

#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"

namespace flatvpr::server {
namespace {

using Clock = std::chrono::steady_clock;

struct HostPort {
  std::string host;
  int port = 0;
};

absl::StatusOr<HostPort> SplitHostPort(const std::string& address) {
  const size_t colon = address.rfind(':');
  if (colon == std::string::npos || colon == 0) {
    return absl::InvalidArgumentError(
        absl::StrCat("listen address '", address, "' is not host:port"));
  }
  HostPort out;
  out.host = address.substr(0, colon);
  if (out.host.size() >= 2 && out.host.front() == '[' && out.host.back() == ']') {
    out.host = out.host.substr(1, out.host.size() - 2);
  }
  if (out.host.empty() ||
      !absl::SimpleAtoi(absl::string_view(address).substr(colon + 1), &out.port) ||
      out.port < 0 || out.port > 65535) {
    return absl::InvalidArgumentError(
        absl::StrCat("listen address '", address, "' is not host:port with a port in [0, 65535]"));
  }
  return out;
}

bool IsLoopback(const sockaddr* address) {
  if (address->sa_family == AF_INET) {
    const auto* v4 = reinterpret_cast<const sockaddr_in*>(address);
    return (ntohl(v4->sin_addr.s_addr) >> 24) == 127;
  }
  if (address->sa_family == AF_INET6) {
    const in6_addr& v6 = reinterpret_cast<const sockaddr_in6*>(address)->sin6_addr;
    if (IN6_IS_ADDR_LOOPBACK(&v6)) return true;
    return IN6_IS_ADDR_V4MAPPED(&v6) && v6.s6_addr[12] == 127;
  }
  return false;
}

// "1.2.3.4" / "::1" (no port).
std::string IpText(const sockaddr* address) {
  char text[INET6_ADDRSTRLEN] = "?";
  if (address->sa_family == AF_INET) {
    inet_ntop(AF_INET, &reinterpret_cast<const sockaddr_in*>(address)->sin_addr, text,
              sizeof(text));
  } else if (address->sa_family == AF_INET6) {
    inet_ntop(AF_INET6, &reinterpret_cast<const sockaddr_in6*>(address)->sin6_addr, text,
              sizeof(text));
  }
  return text;
}

std::string AddressText(const sockaddr* address, int port) {
  return address->sa_family == AF_INET6 ? absl::StrCat("[", IpText(address), "]:", port)
                                        : absl::StrCat(IpText(address), ":", port);
}

void SetPort(sockaddr* address, int port) {
  if (address->sa_family == AF_INET) {
    reinterpret_cast<sockaddr_in*>(address)->sin_port = htons(static_cast<uint16_t>(port));
  } else {
    reinterpret_cast<sockaddr_in6*>(address)->sin6_port = htons(static_cast<uint16_t>(port));
  }
}

int BoundPort(int fd) {
  sockaddr_storage bound{};
  socklen_t length = sizeof(bound);
  if (getsockname(fd, reinterpret_cast<sockaddr*>(&bound), &length) != 0) return 0;
  if (bound.ss_family == AF_INET) return ntohs(reinterpret_cast<sockaddr_in*>(&bound)->sin_port);
  return ntohs(reinterpret_cast<sockaddr_in6*>(&bound)->sin6_port);
}

// A listening socket on `address` (port already set), or errno.
int ListenOn(const sockaddr* address, socklen_t length, int* error) {
  const int fd = socket(address->sa_family, SOCK_STREAM | SOCK_NONBLOCK | SOCK_CLOEXEC, 0);
  if (fd < 0) {
    *error = errno;
    return -1;
  }
  const int one = 1;
  // SO_REUSEADDR lets a restarted server bind while old connections linger
  // in TIME_WAIT; on Linux it never lets two sockets listen on one port
  // (that is SO_REUSEPORT, which is deliberately not set).
  setsockopt(fd, SOL_SOCKET, SO_REUSEADDR, &one, sizeof(one));
  if (address->sa_family == AF_INET6) {
    // The IPv6 wildcard also takes IPv4 (dual stack); a specific address is itself.
    const in6_addr& v6 = reinterpret_cast<const sockaddr_in6*>(address)->sin6_addr;
    const int v6_only = IN6_IS_ADDR_UNSPECIFIED(&v6) ? 0 : 1;
    setsockopt(fd, IPPROTO_IPV6, IPV6_V6ONLY, &v6_only, sizeof(v6_only));
  }
  if (bind(fd, address, length) != 0 || listen(fd, 1024) != 0) {
    *error = errno;
    close(fd);
    return -1;
  }
  return fd;
}

}  // namespace

absl::StatusOr<std::unique_ptr<Listener>> Listener::Bind(const ListenerOptions& options) {
  if (options.max_connections < 1 || options.max_connections_per_peer < 1) {
    return absl::InvalidArgumentError("max_connections and max_connections_per_peer must be >= 1");
  }
  absl::StatusOr<HostPort> host_port = SplitHostPort(options.address);
  if (!host_port.ok()) return host_port.status();
  addrinfo hints{};
  hints.ai_family = AF_UNSPEC;
  hints.ai_socktype = SOCK_STREAM;
  hints.ai_flags = AI_PASSIVE | AI_NUMERICSERV;
  addrinfo* resolved = nullptr;
  const int rc = getaddrinfo(host_port->host.c_str(), "0", &hints, &resolved);
  if (rc != 0 || resolved == nullptr) {
    return absl::NotFoundError(absl::StrCat("cannot resolve the listen host '", host_port->host,
                                            "': ", gai_strerror(rc)));
  }
  std::vector<sockaddr_storage> addresses;
  std::vector<socklen_t> lengths;
  for (const addrinfo* a = resolved; a != nullptr; a = a->ai_next) {
    if (a->ai_family != AF_INET && a->ai_family != AF_INET6) continue;
    sockaddr_storage address{};
    std::memcpy(&address, a->ai_addr, a->ai_addrlen);
    const bool seen = std::any_of(addresses.begin(), addresses.end(), [&](const auto& other) {
      return std::memcmp(&other, &address, sizeof(address)) == 0;
    });
    if (seen) continue;
    addresses.push_back(address);
    lengths.push_back(a->ai_addrlen);
  }
  freeaddrinfo(resolved);
  if (addresses.empty()) {
    return absl::NotFoundError(
        absl::StrCat("the listen host '", host_port->host, "' has no IPv4 or IPv6 address"));
  }

  std::vector<int> fds;
  std::vector<std::string> bound;
  bool loopback_only = true;
  int port = host_port->port;
  auto close_all = [&fds] {
    for (int fd : fds) close(fd);
  };
  for (size_t i = 0; i < addresses.size(); ++i) {
    auto* address = reinterpret_cast<sockaddr*>(&addresses[i]);
    SetPort(address, port);
    int error = 0;
    const int fd = ListenOn(address, lengths[i], &error);
    if (fd < 0) {
      // A name with an address family the host lacks (::1 without IPv6)
      // is served on the others.
      if (error == EADDRNOTAVAIL || error == EAFNOSUPPORT) {
        spdlog::warn("not listening on {}: {}", AddressText(address, port), std::strerror(error));
        continue;
      }
      close_all();
      if (error == EADDRINUSE) {
        return absl::UnavailableError(absl::StrCat(
            "cannot listen on ", AddressText(address, port),
            ": the port is in use by another process (is another flatvpr-server running?)"));
      }
      return absl::UnavailableError(
          absl::StrCat("cannot listen on ", AddressText(address, port), ": ", std::strerror(error)));
    }
    if (port == 0) port = BoundPort(fd);
    fds.push_back(fd);
    bound.push_back(AddressText(address, port));
    loopback_only = loopback_only && IsLoopback(address);
  }
  if (fds.empty()) {
    return absl::UnavailableError(
        absl::StrCat("cannot listen on any address of '", host_port->host, "'"));
  }
  std::unique_ptr<Listener> listener(
      new Listener(options, std::move(fds), port, loopback_only, std::move(bound)));
  listener->wake_fd_ = eventfd(0, EFD_CLOEXEC | EFD_NONBLOCK);
  if (listener->wake_fd_ < 0) {
    return absl::InternalError(absl::StrCat("eventfd: ", std::strerror(errno)));
  }
  return listener;
}

Listener::Listener(ListenerOptions options, std::vector<int> listen_fds, int port,
                   bool loopback_only, std::vector<std::string> bound)
    : options_(std::move(options)),
      listen_fds_(std::move(listen_fds)),
      port_(port),
      loopback_only_(loopback_only),
      bound_(std::move(bound)) {}

Listener::~Listener() { Stop(); }

void Listener::Start(grpc::experimental::ExternalConnectionAcceptor* acceptor) {
  thread_ = std::thread([this, acceptor] { AcceptLoop(acceptor); });
}

void Listener::Stop() {
  std::lock_guard<std::mutex> lock(stop_mu_);
  if (stopped_) return;
  stopped_ = true;
  if (wake_fd_ >= 0) {
    const uint64_t one = 1;
    if (write(wake_fd_, &one, sizeof(one)) < 0) {
      spdlog::warn("listener: cannot wake the accept thread: {}", std::strerror(errno));
    }
  }
  if (thread_.joinable()) thread_.join();
  for (int fd : listen_fds_) close(fd);
  listen_fds_.clear();
  if (wake_fd_ >= 0) close(wake_fd_);
  wake_fd_ = -1;
}

void Listener::AcceptLoop(grpc::experimental::ExternalConnectionAcceptor* acceptor) {
  std::vector<pollfd> polled;
  for (int fd : listen_fds_) polled.push_back({fd, POLLIN, 0});
  polled.push_back({wake_fd_, POLLIN, 0});
  Clock::time_point last_fd_warning{};
  while (true) {
    for (pollfd& p : polled) p.revents = 0;
    if (poll(polled.data(), polled.size(), -1) < 0) {
      if (errno == EINTR) continue;
      spdlog::error("listener: poll failed: {}", std::strerror(errno));
      return;
    }
    if (polled.back().revents != 0) return;  // Stop()
    for (size_t i = 0; i + 1 < polled.size(); ++i) {
      if (polled[i].revents == 0) continue;
      while (true) {
        const int fd = accept4(polled[i].fd, nullptr, nullptr, SOCK_NONBLOCK | SOCK_CLOEXEC);
        if (fd >= 0) {
          AdmitConnection(fd, acceptor);
          continue;
        }
        if (errno == EINTR || errno == ECONNABORTED) continue;
        if (errno == EMFILE || errno == ENFILE) {
          // Out of descriptors: the connection waits in the backlog. Back off
          // instead of spinning on a socket that stays readable.
          if (Clock::now() - last_fd_warning > std::chrono::seconds(10)) {
            last_fd_warning = Clock::now();
            spdlog::error("listener: out of file descriptors ({}); connections wait",
                          std::strerror(errno));
          }
          std::this_thread::sleep_for(std::chrono::milliseconds(100));
        } else if (errno != EAGAIN && errno != EWOULDBLOCK) {
          spdlog::warn("listener: accept failed: {}", std::strerror(errno));
        }
        break;
      }
    }
  }
}

void Listener::PruneLocked() {
  open_.erase(std::remove_if(open_.begin(), open_.end(),
                             [](const Tracked& t) {
                               struct stat now {};
                               return fstat(t.fd, &now) != 0 || now.st_dev != t.device ||
                                      now.st_ino != t.inode;
                             }),
              open_.end());
}

void Listener::AdmitConnection(int fd,
                               grpc::experimental::ExternalConnectionAcceptor* acceptor) {
  sockaddr_storage peer{};
  socklen_t peer_length = sizeof(peer);
  struct stat info {};
  if (getpeername(fd, reinterpret_cast<sockaddr*>(&peer), &peer_length) != 0 ||
      fstat(fd, &info) != 0) {
    close(fd);  // the peer has gone already
    return;
  }
  std::string peer_ip = IpText(reinterpret_cast<const sockaddr*>(&peer));
  {
    std::lock_guard<std::mutex> lock(mu_);
    PruneLocked();
    const auto of_peer = std::count_if(open_.begin(), open_.end(),
                                       [&](const Tracked& t) { return t.peer_ip == peer_ip; });
    const bool over_total = static_cast<int64_t>(open_.size()) >= options_.max_connections;
    if (over_total || of_peer >= options_.max_connections_per_peer) {
      const int64_t refused = refused_.fetch_add(1) + 1;
      // One line for the first refusal and every 100th after it.
      if (refused % 100 == 1) {
        spdlog::warn(
            "listener: refused a connection from {}: {} open ({} from it); limits "
            "max_connections {}, max_connections_per_peer {} ({} refused so far)",
            peer_ip, open_.size(), of_peer, options_.max_connections,
            options_.max_connections_per_peer, refused);
      }
      close(fd);
      return;
    }
    open_.push_back({fd, info.st_dev, info.st_ino, std::move(peer_ip)});
  }
  const int one = 1;
  setsockopt(fd, IPPROTO_TCP, TCP_NODELAY, &one, sizeof(one));
  grpc::experimental::ExternalConnectionAcceptor::NewConnectionParameters connection;
  connection.listener_fd = -1;
  connection.fd = fd;  // gRPC's from here on: it closes it when the connection ends
  acceptor->HandleNewConnection(&connection);
}

int64_t Listener::OpenConnections() {
  std::lock_guard<std::mutex> lock(mu_);
  PruneLocked();
  return static_cast<int64_t>(open_.size());
}

}  // namespace flatvpr::server
