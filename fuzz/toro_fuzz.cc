// Fuzzes io::ParseToro (core/io/pose_graph_io.h); invariants in pose_graph_fuzz.h.
#include "core/io/pose_graph_io.h"
#include "fuzz/pose_graph_fuzz.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  flatvpr::fuzz::FuzzPoseGraphText(data, size, flatvpr::io::ParseToro, flatvpr::io::FormatToro);
  return 0;
}
