# One INTERFACE target carries the project's compile settings; every project
# target links it PRIVATE. Third-party headers are included as SYSTEM so that
# -Werror applies to our own code only.
add_library(flatvpr_warnings INTERFACE)
add_library(flatvpr::warnings ALIAS flatvpr_warnings)
target_compile_options(flatvpr_warnings INTERFACE -Wall -Wextra -Werror)
# GCC 12 reports -Wmaybe-uninitialized inside its own avx512fintrin.h when
# Eigen's AVX-512 packets are inlined (GCC bug 105593): a false positive in a
# system header that -Werror would turn into a build failure.
if(CMAKE_CXX_COMPILER_ID STREQUAL "GNU")
  target_compile_options(flatvpr_warnings INTERFACE -Wno-maybe-uninitialized)
  if(FLATVPR_SANITIZE)
    # The same false positive, reported as -Wuninitialized once sanitizers
    # change the inlining.
    target_compile_options(flatvpr_warnings INTERFACE -Wno-uninitialized)
  endif()
endif()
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

# flatvpr_library(NAME module SOURCES ... PUBLIC_DEPS ... PRIVATE_DEPS ...)
# One folder = one library `flatvpr_<module>` aliased `flatvpr::<module>`.
# Sources listed but not yet written are skipped, so that modules can be
# brought up file by file.
function(flatvpr_library)
  cmake_parse_arguments(L "" "NAME" "SOURCES;PUBLIC_DEPS;PRIVATE_DEPS" ${ARGN})
  set(present "")
  foreach(src ${L_SOURCES})
    if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/${src})
      list(APPEND present ${src})
    endif()
  endforeach()
  if(NOT present)
    set(placeholder ${CMAKE_CURRENT_BINARY_DIR}/flatvpr_${L_NAME}_placeholder.cc)
    file(WRITE ${placeholder} "// no sources written yet\n")
    list(APPEND present ${placeholder})
  endif()
  add_library(flatvpr_${L_NAME} STATIC ${present})
  add_library(flatvpr::${L_NAME} ALIAS flatvpr_${L_NAME})
  set_target_properties(flatvpr_${L_NAME} PROPERTIES LINKER_LANGUAGE CXX)
  target_link_libraries(flatvpr_${L_NAME} PUBLIC flatvpr::common ${L_PUBLIC_DEPS} PRIVATE flatvpr::warnings ${L_PRIVATE_DEPS})
endfunction()

# Like flatvpr_add_test, but silently skipped while its first source is absent.
function(flatvpr_optional_test)
  cmake_parse_arguments(T "" "NAME;LABEL" "SOURCES;LIBS" ${ARGN})
  list(GET T_SOURCES 0 first)
  if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/${first})
    flatvpr_add_test(NAME ${T_NAME} SOURCES ${T_SOURCES} LIBS ${T_LIBS} LABEL ${T_LABEL})
  endif()
endfunction()

# flatvpr_optional_bench(NAME n SOURCES ... LIBS ...): a Google Benchmark binary.
function(flatvpr_optional_bench)
  cmake_parse_arguments(B "" "NAME" "SOURCES;LIBS" ${ARGN})
  list(GET B_SOURCES 0 first)
  if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/${first})
    add_executable(${B_NAME} ${B_SOURCES})
    target_link_libraries(${B_NAME} PRIVATE ${B_LIBS} benchmark::benchmark flatvpr::warnings)
  endif()
endfunction()
