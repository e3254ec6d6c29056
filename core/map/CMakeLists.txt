flatvpr_library(NAME map
  SOURCES route.cc anchors.cc sparse_map.cc map_codec.cc)
