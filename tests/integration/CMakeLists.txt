# Integration tests (label large): the real flatvpr-server binary on a free
# loopback port with a temporary database, driven by the real client library
# and CLI. Binary paths are compiled in from generator expressions.
if(NOT TARGET flatvpr-server OR NOT TARGET flatvpr OR NOT TARGET flatvpr-sim)
  message(STATUS "tests/integration: flatvpr-server, flatvpr or flatvpr-sim missing; skipped")
  return()
endif()
find_package(Protobuf REQUIRED)
find_package(gRPC CONFIG REQUIRED)

add_library(flatvpr_integration_harness STATIC server_process.cc)
target_include_directories(flatvpr_integration_harness PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(flatvpr_integration_harness
  PUBLIC flatvpr::client
  PRIVATE flatvpr::warnings)
target_compile_definitions(flatvpr_integration_harness PRIVATE
  FLATVPR_SERVER_BIN="$<TARGET_FILE:flatvpr-server>"
  FLATVPR_CLI_BIN="$<TARGET_FILE:flatvpr>"
  FLATVPR_SIM_BIN="$<TARGET_FILE:flatvpr-sim>")
add_dependencies(flatvpr_integration_harness flatvpr-server flatvpr flatvpr-sim)

foreach(name service validation queries reflection pgo limits)
  flatvpr_add_test(NAME integration_${name}_test SOURCES ${name}_test.cc
    LIBS flatvpr_integration_harness nlohmann_json::nlohmann_json LABEL large)
endforeach()
flatvpr_add_test(NAME integration_localize_test SOURCES localize_test.cc
  LIBS flatvpr_integration_harness flatvpr::mcl flatvpr::map flatvpr::learn
    nlohmann_json::nlohmann_json LABEL large)
flatvpr_add_test(NAME integration_security_test SOURCES security_test.cc
  LIBS flatvpr_integration_harness flatvpr::server_lib nlohmann_json::nlohmann_json LABEL large)
flatvpr_add_test(NAME integration_backup_test SOURCES backup_test.cc
  LIBS flatvpr_integration_harness flatvpr::server_lib nlohmann_json::nlohmann_json LABEL large)
foreach(name security backup)
  target_compile_definitions(integration_${name}_test PRIVATE
    FLATVPR_SERVER_BIN_FOR_TEST="$<TARGET_FILE:flatvpr-server>")
endforeach()
# Issue 13: integrity (ids, one process per database and port, memory
# bounds, secrets, loopback, stale backups) and resource bounds (uploads,
# streams and connections, pages, imported metadata, logs and answers).
flatvpr_add_test(NAME integration_integrity_test SOURCES integrity_test.cc
  LIBS flatvpr_integration_harness nlohmann_json::nlohmann_json LABEL large)
flatvpr_add_test(NAME integration_resources_test SOURCES resources_test.cc
  LIBS flatvpr_integration_harness flatvpr::server_lib flatvpr::map nlohmann_json::nlohmann_json
  LABEL large)
# The public 2-D benchmark graphs of ../shared/data/pgo_2d (skipped when absent).
target_compile_definitions(integration_pgo_test PRIVATE
  FLATVPR_SHARED_DIR="${PROJECT_SOURCE_DIR}/../shared")

# The Python example client against a real server (python3-grpcio and the
# stubs generated into ${CMAKE_BINARY_DIR}/python).
find_program(FLATVPR_TEST_PYTHON python3 PATHS /usr/bin NO_DEFAULT_PATH)
if(FLATVPR_TEST_PYTHON AND TARGET flatvpr_python_stubs)
  add_test(NAME integration_python_example
    COMMAND ${FLATVPR_TEST_PYTHON} ${CMAKE_CURRENT_SOURCE_DIR}/run_python_example.py
      --server-bin $<TARGET_FILE:flatvpr-server>
      --sim-bin $<TARGET_FILE:flatvpr-sim>
      --example ${PROJECT_SOURCE_DIR}/examples/python/flatvpr_example.py
      --stubs ${CMAKE_BINARY_DIR}/python)
  set_tests_properties(integration_python_example PROPERTIES LABELS large TIMEOUT 120)
endif()
# Crash consistency: SIGKILLs the real server during writes (FLATVPR_CRASH_KILLS
# kills, default 50; the soak script passes more).
flatvpr_add_test(NAME integration_crash_test SOURCES crash_test.cc
  LIBS flatvpr_integration_harness nlohmann_json::nlohmann_json LABEL large)
# Disk full and read-only database on a small tmpfs the test mounts (root).
flatvpr_add_test(NAME integration_disk_test SOURCES disk_test.cc
  LIBS flatvpr_integration_harness nlohmann_json::nlohmann_json LABEL large)
