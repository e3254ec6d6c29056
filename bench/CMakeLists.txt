# Benchmarks (Google Benchmark). Speed targets are checked here, not in tests.
foreach(module learn map query pgo mcl nav policy storage)
  if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/${module}/CMakeLists.txt)
    add_subdirectory(${module})
  endif()
endforeach()
