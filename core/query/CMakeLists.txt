flatvpr_library(NAME query
  SOURCES exact_index.cc hnsw_index.cc flann_index.cc spatial_index.cc evaluation.cc place_search.cc
  PUBLIC_DEPS flatvpr::map hnswlib::hnswlib PkgConfig::FLANN OpenMP::OpenMP_CXX)
