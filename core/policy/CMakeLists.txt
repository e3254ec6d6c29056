# Learned navigation policies (issue 16): FlatDQN (and FlatDT, FlatDM to
# come) on libtorch, Debian's libtorch-dev (CPU). Only this library links
# torch; its headers do not include it, so nothing else in core depends on it.
find_package(Torch REQUIRED)
flatvpr_library(NAME policy
  SOURCES dqn.cc
  PUBLIC_DEPS flatvpr::nav
  PRIVATE_DEPS torch)
