// GET over loopback HTTP for the tests that scrape /metrics (a server test
// in-process, the integration tests against the real binary).
#ifndef FLATVPR_TESTS_COMMON_HTTP_GET_H_
#define FLATVPR_TESTS_COMMON_HTTP_GET_H_

#include <arpa/inet.h>
#include <netinet/in.h>
#include <sys/socket.h>
#include <sys/time.h>
#include <unistd.h>

#include <string>

#include "absl/status/statusor.h"
#include "absl/strings/str_cat.h"

namespace flatvpr {

// GET http://127.0.0.1:<port><path> with a plain socket (HTTP/1.0, so the
// server closes after the body), 5 s send/receive timeouts; the body of a
// 200 answer.
inline absl::StatusOr<std::string> HttpGet(int port, const std::string& path) {
  const int fd = ::socket(AF_INET, SOCK_STREAM, 0);
  if (fd < 0) return absl::InternalError("socket() failed");
  timeval timeout{};
  timeout.tv_sec = 5;
  ::setsockopt(fd, SOL_SOCKET, SO_RCVTIMEO, &timeout, sizeof(timeout));
  ::setsockopt(fd, SOL_SOCKET, SO_SNDTIMEO, &timeout, sizeof(timeout));  // bounds connect() too
  sockaddr_in address{};
  address.sin_family = AF_INET;
  address.sin_port = htons(static_cast<uint16_t>(port));
  address.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  if (::connect(fd, reinterpret_cast<const sockaddr*>(&address), sizeof(address)) != 0) {
    ::close(fd);
    return absl::UnavailableError(absl::StrCat("cannot connect to 127.0.0.1:", port));
  }
  const std::string request =
      absl::StrCat("GET ", path, " HTTP/1.0\r\nHost: 127.0.0.1\r\nConnection: close\r\n\r\n");
  if (::send(fd, request.data(), request.size(), MSG_NOSIGNAL) !=
      static_cast<ssize_t>(request.size())) {
    ::close(fd);
    return absl::UnavailableError("send() failed");
  }
  std::string answer;
  char buffer[8192];
  while (answer.size() < (8u << 20)) {
    const ssize_t n = ::recv(fd, buffer, sizeof(buffer), 0);
    if (n < 0) {
      ::close(fd);
      return absl::DeadlineExceededError("recv() failed or timed out");
    }
    if (n == 0) break;
    answer.append(buffer, static_cast<size_t>(n));
  }
  ::close(fd);
  const size_t end_of_headers = answer.find("\r\n\r\n");
  if (answer.compare(0, 9, "HTTP/1.1 ") != 0 && answer.compare(0, 9, "HTTP/1.0 ") != 0) {
    return absl::DataLossError(absl::StrCat("not an HTTP answer: ", answer.substr(0, 80)));
  }
  if (answer.compare(9, 3, "200") != 0 || end_of_headers == std::string::npos) {
    return absl::DataLossError(absl::StrCat("HTTP status: ", answer.substr(0, answer.find('\r'))));
  }
  return answer.substr(end_of_headers + 4);
}

}  // namespace flatvpr

#endif  // FLATVPR_TESTS_COMMON_HTTP_GET_H_
