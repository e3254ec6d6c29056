# server/: status mapping and proto conversions, compiled directly from their
# sources (server/CMakeLists.txt may later provide them as a library).
flatvpr_add_test(NAME server_convert_test
  SOURCES status_mapping_test.cc proto_convert_test.cc
          ${PROJECT_SOURCE_DIR}/server/proto_convert.cc
  LIBS flatvpr::proto flatvpr::grpc_status flatvpr::learn flatvpr::query flatvpr::em)

# server/: job pool, tracker, LRU cache and config (unit), and the whole
# server in-process on an ephemeral loopback port (medium).
if(TARGET flatvpr::server_lib)
flatvpr_optional_test(NAME server_unit_test
  SOURCES job_pool_test.cc job_tracker_test.cc lru_cache_test.cc server_config_test.cc auth_test.cc
          admission_test.cc listener_test.cc resource_bounds_test.cc
  LIBS flatvpr::server_lib
  LABEL small)
flatvpr_optional_test(NAME server_pgo_convert_test
  SOURCES pgo_convert_test.cc
  LIBS flatvpr::server_lib
  LABEL small)
flatvpr_optional_test(NAME server_localization_convert_test
  SOURCES localization_convert_test.cc
  LIBS flatvpr::server_lib
  LABEL small)
flatvpr_optional_test(NAME server_e2e_test
  SOURCES server_e2e_test.cc
  LIBS flatvpr::server_lib
  LABEL medium)
# Prometheus endpoint scraped over loopback HTTP, request ids (medium).
flatvpr_optional_test(NAME server_metrics_test
  SOURCES metrics_test.cc
  LIBS flatvpr::server_lib
  LABEL medium)
endif()
