# The synthetic multi-season world (DESIGN.md §10, docs/WORLD.md).
# OpenMP renders a session's frames in parallel; each frame has its own
# random stream, so the output does not depend on the thread count.
flatvpr_library(NAME sim
  SOURCES world.cc
  PUBLIC_DEPS OpenMP::OpenMP_CXX)
