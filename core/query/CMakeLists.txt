flatvpr_library(NAME query
  SOURCES exact_index.cc hnsw_index.cc flann_index.cc spatial_index.cc evaluation.cc place_search.cc
          sequence_search.cc
  PUBLIC_DEPS flatvpr::map hnswlib::hnswlib PkgConfig::FLANN OpenMP::OpenMP_CXX)
# hnswlib 0.6.2's SSE prefetch in searchBaseLayer reads the link one past the
# end of a neighbour list (hnswalg.h:214, *(datal + j + 1) at the last j): a
# 4-byte out-of-bounds heap read that malloc's rounding makes harmless in
# practice, but that AddressSanitizer rightly reports. A sanitizer build
# compiles the index without hnswlib's manual vectorization, which has no such
# prefetch (hnsw_index.cc is the only file that includes hnswlib).
if(FLATVPR_SANITIZE MATCHES "address")
  set_source_files_properties(hnsw_index.cc PROPERTIES COMPILE_DEFINITIONS NO_MANUAL_VECTORIZATION)
endif()
