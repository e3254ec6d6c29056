# Command-line tools built on the core: flatvpr-sim, flatvpr-bench.
foreach(tool sim bench)
  if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/${tool}/CMakeLists.txt)
    add_subdirectory(${tool})
  endif()
endforeach()
