flatvpr_optional_test(NAME map_route_test SOURCES route_test.cc LIBS flatvpr::map)
flatvpr_optional_test(NAME map_anchors_test SOURCES anchors_test.cc LIBS flatvpr::map)
flatvpr_optional_test(NAME map_sparse_map_test SOURCES sparse_map_test.cc LIBS flatvpr::map)
flatvpr_optional_test(NAME map_codec_test SOURCES map_codec_test.cc LIBS flatvpr::map flatvpr::learn)
