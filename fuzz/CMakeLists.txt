# libFuzzer targets for every parser of untrusted input (fuzz/README.md).
# Configure with clang and FLATVPR_SANITIZE=address,undefined,fuzzer-no-link
# (so that the libraries under test carry coverage instrumentation and the
# sanitizers); scripts/fuzz does both.
if(NOT CMAKE_CXX_COMPILER_ID STREQUAL "Clang")
  message(FATAL_ERROR "FLATVPR_FUZZ needs clang (libFuzzer); configure with CXX=clang++-14")
endif()
if(NOT FLATVPR_SANITIZE MATCHES "fuzzer-no-link")
  message(WARNING "FLATVPR_FUZZ without fuzzer-no-link in FLATVPR_SANITIZE: the libraries "
                  "under test are not coverage-instrumented and fuzzing is blind")
endif()

add_custom_target(flatvpr_fuzz)

# flatvpr_fuzz_target(NAME n SOURCES ... LIBS ...): a libFuzzer binary.
function(flatvpr_fuzz_target)
  cmake_parse_arguments(F "" "NAME" "SOURCES;LIBS" ${ARGN})
  add_executable(${F_NAME} ${F_SOURCES})
  target_link_libraries(${F_NAME} PRIVATE ${F_LIBS} flatvpr::warnings)
  target_compile_options(${F_NAME} PRIVATE -fsanitize=fuzzer)
  target_link_options(${F_NAME} PRIVATE -fsanitize=fuzzer)
  add_dependencies(flatvpr_fuzz ${F_NAME})
endfunction()

flatvpr_fuzz_target(NAME npy_fuzz SOURCES npy_fuzz.cc LIBS flatvpr::io)
flatvpr_fuzz_target(NAME pose_csv_fuzz SOURCES pose_csv_fuzz.cc LIBS flatvpr::io)
flatvpr_fuzz_target(NAME nclt_fuzz SOURCES nclt_fuzz.cc LIBS flatvpr::io)
flatvpr_fuzz_target(NAME g2o_fuzz SOURCES g2o_fuzz.cc LIBS flatvpr::io flatvpr::pgo)
flatvpr_fuzz_target(NAME toro_fuzz SOURCES toro_fuzz.cc LIBS flatvpr::io flatvpr::pgo)
flatvpr_fuzz_target(NAME map_codec_fuzz SOURCES map_codec_fuzz.cc LIBS flatvpr::map flatvpr::learn)
flatvpr_fuzz_target(NAME adapter_codec_fuzz SOURCES adapter_codec_fuzz.cc LIBS flatvpr::learn)

# Regenerates the binary seeds of fuzz/corpus/ (not run by scripts/fuzz).
add_executable(make_fuzz_seeds make_seeds.cc)
target_link_libraries(make_fuzz_seeds PRIVATE flatvpr::io flatvpr::map flatvpr::learn flatvpr::warnings)

# The server's request validation. proto_convert.cc is compiled in directly
# (it needs only the generated messages and core/), rather than linking all of
# flatvpr::server_lib with its services, storage and gRPC.
if(TARGET flatvpr::proto AND TARGET flatvpr::em)
  flatvpr_fuzz_target(NAME proto_convert_fuzz
    SOURCES proto_convert_fuzz.cc ${PROJECT_SOURCE_DIR}/server/proto_convert.cc
    LIBS flatvpr::proto flatvpr::learn flatvpr::map flatvpr::query flatvpr::em)
endif()
