# One INTERFACE target carries the project's compile settings; every project
# target links it PRIVATE. Third-party headers are included as SYSTEM so that
# -Werror applies to our own code only.
add_library(flatvpr_warnings INTERFACE)
add_library(flatvpr::warnings ALIAS flatvpr_warnings)
target_compile_options(flatvpr_warnings INTERFACE -Wall -Wextra -Werror)
target_compile_features(flatvpr_warnings INTERFACE cxx_std_20)
if(FLATVPR_NATIVE)
  target_compile_options(flatvpr_warnings INTERFACE -march=native)
endif()
if(FLATVPR_SANITIZE)
  target_compile_options(flatvpr_warnings INTERFACE -fsanitize=${FLATVPR_SANITIZE} -fno-omit-frame-pointer)
  target_link_options(flatvpr_warnings INTERFACE -fsanitize=${FLATVPR_SANITIZE})
endif()

# hnswlib is header-only; Debian ships it without a CMake config on some releases.
if(NOT TARGET hnswlib::hnswlib)
  add_library(flatvpr_hnswlib INTERFACE)
  target_include_directories(flatvpr_hnswlib SYSTEM INTERFACE ${HNSWLIB_INCLUDE_DIR})
  add_library(hnswlib::hnswlib ALIAS flatvpr_hnswlib)
endif()

# flatvpr_add_test(NAME name SOURCES ... LIBS ... LABEL small|medium|large)
function(flatvpr_add_test)
  cmake_parse_arguments(T "" "NAME;LABEL" "SOURCES;LIBS" ${ARGN})
  add_executable(${T_NAME} ${T_SOURCES})
  target_link_libraries(${T_NAME} PRIVATE ${T_LIBS} GTest::gtest GTest::gtest_main flatvpr::warnings)
  target_include_directories(${T_NAME} PRIVATE ${PROJECT_SOURCE_DIR})
  if(NOT T_LABEL)
    set(T_LABEL small)
  endif()
  gtest_discover_tests(${T_NAME} PROPERTIES LABELS ${T_LABEL} DISCOVERY_TIMEOUT 60)
endfunction()
