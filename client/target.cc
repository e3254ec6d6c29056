#include "client/target.h"

#include <string>
#include <vector>

#include "absl/strings/match.h"
#include "absl/strings/numbers.h"
#include "absl/strings/str_split.h"

namespace flatvpr::client {
namespace {

bool IsPort(absl::string_view text) {
  int port = 0;
  return !text.empty() && absl::SimpleAtoi(text, &port) && port > 0 && port < 65536;
}

bool IsLoopbackIpv4(absl::string_view host) {
  const std::vector<absl::string_view> parts = absl::StrSplit(host, '.');
  if (parts.size() != 4 || parts[0] != "127") return false;
  for (absl::string_view part : parts) {
    int value = 0;
    if (part.empty() || !absl::SimpleAtoi(part, &value) || value < 0 || value > 255) return false;
  }
  return true;
}

}  // namespace

bool IsLoopbackTarget(absl::string_view target) {
  for (absl::string_view prefix : {"dns:///", "ipv4:", "ipv6:"}) {
    if (absl::ConsumePrefix(&target, prefix)) break;
  }
  if (absl::ConsumePrefix(&target, "[::1]:")) return IsPort(target);
  const size_t colon = target.rfind(':');
  if (colon == absl::string_view::npos) return false;
  const absl::string_view host = target.substr(0, colon);
  const absl::string_view port = target.substr(colon + 1);
  if (!IsPort(port)) return false;
  return host == "localhost" || IsLoopbackIpv4(host);
}

}  // namespace flatvpr::client
