#include "server/listener.h"

#include <arpa/inet.h>
#include <netinet/in.h>
#include <poll.h>
#include <sys/socket.h>
#include <unistd.h>

#include <atomic>
#include <chrono>
#include <mutex>
#include <thread>
#include <vector>

#include <gtest/gtest.h>

namespace flatvpr::server {
namespace {

// Stands in for gRPC: keeps every connection it is handed open until told
// to close one.
class HoldingAcceptor : public grpc::experimental::ExternalConnectionAcceptor {
 public:
  ~HoldingAcceptor() override {
    for (int fd : fds_) close(fd);
  }
  void HandleNewConnection(NewConnectionParameters* p) override {
    std::lock_guard<std::mutex> lock(mu_);
    fds_.push_back(p->fd);
  }
  int count() {
    std::lock_guard<std::mutex> lock(mu_);
    return static_cast<int>(fds_.size());
  }
  void CloseOne() {
    std::lock_guard<std::mutex> lock(mu_);
    close(fds_.back());
    fds_.pop_back();
  }

 private:
  std::mutex mu_;
  std::vector<int> fds_;
};

int ConnectTo(int port) {
  const int fd = socket(AF_INET, SOCK_STREAM, 0);
  sockaddr_in address{};
  address.sin_family = AF_INET;
  address.sin_port = htons(static_cast<uint16_t>(port));
  address.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  if (connect(fd, reinterpret_cast<sockaddr*>(&address), sizeof(address)) != 0) {
    close(fd);
    return -1;
  }
  return fd;
}

// True when the server closed `fd` within `timeout` (a read sees EOF).
bool ClosedByServer(int fd, std::chrono::milliseconds timeout) {
  pollfd p{fd, POLLIN, 0};
  if (poll(&p, 1, static_cast<int>(timeout.count())) <= 0) return false;
  char byte = 0;
  return recv(fd, &byte, 1, 0) <= 0;
}

// Waits (bounded) until `acceptor` holds `n` connections.
bool WaitForCount(HoldingAcceptor& acceptor, int n) {
  for (int i = 0; i < 200 && acceptor.count() < n; ++i) {
    std::this_thread::sleep_for(std::chrono::milliseconds(5));
  }
  return acceptor.count() == n;
}

TEST(ListenerTest, LoopbackIsKnownByTheBoundAddressNotByTheName) {
  absl::StatusOr<std::unique_ptr<Listener>> v4 = Listener::Bind({.address = "127.0.0.1:0"});
  ASSERT_TRUE(v4.ok()) << v4.status();
  EXPECT_TRUE((*v4)->loopback_only());
  EXPECT_GT((*v4)->port(), 0);
  absl::StatusOr<std::unique_ptr<Listener>> name = Listener::Bind({.address = "localhost:0"});
  ASSERT_TRUE(name.ok()) << name.status();
  EXPECT_TRUE((*name)->loopback_only());
  absl::StatusOr<std::unique_ptr<Listener>> any = Listener::Bind({.address = "0.0.0.0:0"});
  ASSERT_TRUE(any.ok()) << any.status();
  EXPECT_FALSE((*any)->loopback_only());
  // The text check this replaces took "127.evil.invalid" for loopback; it
  // is a DNS name (which does not resolve here, and would not be loopback
  // if it did).
  absl::StatusOr<std::unique_ptr<Listener>> evil =
      Listener::Bind({.address = "127.evil.invalid:0"});
  ASSERT_FALSE(evil.ok());
  EXPECT_EQ(evil.status().code(), absl::StatusCode::kNotFound);
  for (const char* bad : {"127.0.0.1", ":50051", "127.0.0.1:99999", "127.0.0.1:x"}) {
    EXPECT_EQ(Listener::Bind({.address = bad}).status().code(),
              absl::StatusCode::kInvalidArgument)
        << bad;
  }
}

TEST(ListenerTest, APortAnotherSocketHoldsIsRefused) {
  absl::StatusOr<std::unique_ptr<Listener>> first = Listener::Bind({.address = "127.0.0.1:0"});
  ASSERT_TRUE(first.ok()) << first.status();
  const std::string taken = "127.0.0.1:" + std::to_string((*first)->port());
  absl::StatusOr<std::unique_ptr<Listener>> second = Listener::Bind({.address = taken});
  ASSERT_FALSE(second.ok());
  EXPECT_EQ(second.status().code(), absl::StatusCode::kUnavailable);
  EXPECT_NE(second.status().message().find("in use by another process"), std::string::npos)
      << second.status();
  // Free again once the first stops.
  (*first)->Stop();
  EXPECT_TRUE(Listener::Bind({.address = taken}).ok());
}

TEST(ListenerTest, ConnectionsBeyondTheBoundAreClosedAtOnceAndCounted) {
  absl::StatusOr<std::unique_ptr<Listener>> listener = Listener::Bind(
      {.address = "127.0.0.1:0", .max_connections = 2, .max_connections_per_peer = 2});
  ASSERT_TRUE(listener.ok()) << listener.status();
  HoldingAcceptor acceptor;
  (*listener)->Start(&acceptor);
  const int port = (*listener)->port();
  const int a = ConnectTo(port);
  const int b = ConnectTo(port);
  ASSERT_GE(a, 0);
  ASSERT_GE(b, 0);
  ASSERT_TRUE(WaitForCount(acceptor, 2));
  EXPECT_EQ((*listener)->OpenConnections(), 2);
  const int c = ConnectTo(port);  // TCP accepts it; the listener closes it
  ASSERT_GE(c, 0);
  EXPECT_TRUE(ClosedByServer(c, std::chrono::milliseconds(2000)));
  EXPECT_EQ((*listener)->refused_connections(), 1);
  EXPECT_EQ(acceptor.count(), 2);
  // A connection that ends frees its place (noticed at the next accept).
  acceptor.CloseOne();
  EXPECT_EQ((*listener)->OpenConnections(), 1);
  const int d = ConnectTo(port);
  ASSERT_GE(d, 0);
  EXPECT_TRUE(WaitForCount(acceptor, 2));
  EXPECT_FALSE(ClosedByServer(d, std::chrono::milliseconds(100)));
  for (int fd : {a, b, c, d}) close(fd);
  (*listener)->Stop();
}

TEST(ListenerTest, OnePeerCannotTakeEveryConnection) {
  absl::StatusOr<std::unique_ptr<Listener>> listener = Listener::Bind(
      {.address = "127.0.0.1:0", .max_connections = 10, .max_connections_per_peer = 1});
  ASSERT_TRUE(listener.ok()) << listener.status();
  HoldingAcceptor acceptor;
  (*listener)->Start(&acceptor);
  const int a = ConnectTo((*listener)->port());
  ASSERT_TRUE(WaitForCount(acceptor, 1));
  const int b = ConnectTo((*listener)->port());
  EXPECT_TRUE(ClosedByServer(b, std::chrono::milliseconds(2000)));
  EXPECT_EQ((*listener)->refused_connections(), 1);
  close(a);
  close(b);
}

}  // namespace
}  // namespace flatvpr::server
