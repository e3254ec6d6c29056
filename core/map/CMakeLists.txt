flatvpr_library(NAME map
  SOURCES route.cc anchors.cc anchor_selection.cc sparse_map.cc map_codec.cc product_quantizer.cc
          coded_map.cc)
