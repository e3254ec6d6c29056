# flatvpr-server (DESIGN.md §9): thin gRPC handlers over core/ and storage/.
# Everything but main.cc is the library flatvpr::server_lib, so that tests can
# start the server in-process.
if(NOT TARGET flatvpr::storage OR NOT TARGET flatvpr::proto)
  message(STATUS "server/: flatvpr::storage or flatvpr::proto missing; flatvpr-server not built")
  return()
endif()

# Imported targets are directory-scoped: find them here too.
find_package(Protobuf REQUIRED)
find_package(gRPC CONFIG REQUIRED)
find_package(OpenSSL REQUIRED)  # SHA-256 and constant-time comparison of API keys
find_package(prometheus-cpp CONFIG REQUIRED)  # /metrics (Debian prometheus-cpp-dev)

flatvpr_library(NAME server_lib
  SOURCES
    server_config.cc
    admission.cc
    method_table.cc
    byte_budget.cc
    stream_watchdog.cc
    deferred_writes.cc
    listener.cc
    paging.cc
    server_state.cc
    job_pool.cc
    job_tracker.cc
    loaded_map.cc
    metrics.cc
    request_log.cc
    shutdown_signal.cc
    proto_convert.cc
    auth.cc
    session_service.cc
    adapter_service.cc
    map_service.cc
    job_service.cc
    query_service.cc
    evaluation_service.cc
    pgo_convert.cc
    pgo_service.cc
    localization_convert.cc
    localization_service.cc
    admin_service.cc
    job_runner.cc
    flatvpr_server.cc
  PUBLIC_DEPS
    flatvpr::grpc_status
    flatvpr::proto
    flatvpr::storage
    flatvpr::learn
    flatvpr::map
    flatvpr::query
    flatvpr::em
    flatvpr::pgo
    flatvpr::mcl
    gRPC::grpc++
    gRPC::grpc++_reflection
    spdlog::spdlog
  PRIVATE_DEPS
    CLI11::CLI11
    nlohmann_json::nlohmann_json
    OpenSSL::Crypto
    prometheus-cpp::pull)

if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/main.cc)
  add_executable(flatvpr-server main.cc)
  target_link_libraries(flatvpr-server PRIVATE flatvpr::server_lib flatvpr::warnings)
endif()
