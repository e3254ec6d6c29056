# Learned navigation policies (issue 16): FlatDQN (and FlatDT, FlatDM to
# come) on libtorch, Debian's libtorch-dev (CPU). Only this library links
# torch; its headers do not include it, so nothing else in core depends on it.
#
# Debian's libtorch calls the system BLAS (libblas.so.3), which scripts/setup
# keeps at the reference implementation: OpenBLAS as the system BLAS would be
# loaded into flatvpr-server too (through SuiteSparse), where its 60 kB of
# thread-local storage leaves civetweb's small thread stacks too little room
# (a SIGSEGV in the metrics exposer). Programs that link this library link
# OpenBLAS directly instead, so its sgemm serves libtorch there (14× faster
# DQN training than the reference BLAS, docs/RESULTS.md).
find_package(Torch REQUIRED)
flatvpr_library(NAME policy
  SOURCES dqn.cc diffusion_policy.cc
  PUBLIC_DEPS flatvpr::nav
  PRIVATE_DEPS torch)
set(FLATVPR_OPENBLAS /usr/lib/x86_64-linux-gnu/libopenblas.so.0)
if(EXISTS ${FLATVPR_OPENBLAS})
  target_link_libraries(flatvpr_policy PUBLIC ${FLATVPR_OPENBLAS})
else()
  message(WARNING "OpenBLAS (Debian's libopenblas0-pthread) not found: libtorch runs on the "
                  "reference BLAS, and FlatDQN trains ~14x slower")
endif()
