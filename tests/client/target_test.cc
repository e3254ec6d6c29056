#include "client/target.h"

#include <gtest/gtest.h>

namespace flatvpr::client {
namespace {

TEST(IsLoopbackTarget, AcceptsLoopbackHostsWithAPort) {
  EXPECT_TRUE(IsLoopbackTarget("127.0.0.1:50051"));
  EXPECT_TRUE(IsLoopbackTarget("127.1.2.3:1"));
  EXPECT_TRUE(IsLoopbackTarget("localhost:8080"));
  EXPECT_TRUE(IsLoopbackTarget("[::1]:50051"));
  EXPECT_TRUE(IsLoopbackTarget("ipv4:127.0.0.1:50051"));
  EXPECT_TRUE(IsLoopbackTarget("dns:///localhost:50051"));
}

TEST(IsLoopbackTarget, RefusesOtherHosts) {
  EXPECT_FALSE(IsLoopbackTarget("10.0.0.1:50051"));
  EXPECT_FALSE(IsLoopbackTarget("0.0.0.0:50051"));
  EXPECT_FALSE(IsLoopbackTarget("example.com:50051"));
  EXPECT_FALSE(IsLoopbackTarget("127.0.0.1.example.com:50051"));
  EXPECT_FALSE(IsLoopbackTarget("localhost.evil:50051"));
  EXPECT_FALSE(IsLoopbackTarget("[::2]:50051"));
  EXPECT_FALSE(IsLoopbackTarget("128.0.0.1:50051"));
}

TEST(IsLoopbackTarget, RefusesMalformedAddresses) {
  EXPECT_FALSE(IsLoopbackTarget("127.0.0.1"));
  EXPECT_FALSE(IsLoopbackTarget("127.0.0.1:"));
  EXPECT_FALSE(IsLoopbackTarget("127.0.0.1:0"));
  EXPECT_FALSE(IsLoopbackTarget("127.0.0.1:70000"));
  EXPECT_FALSE(IsLoopbackTarget("127.0.0.256:1"));
  EXPECT_FALSE(IsLoopbackTarget(""));
}

}  // namespace
}  // namespace flatvpr::client
