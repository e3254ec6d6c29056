# The numerical core: one library per folder (see ../shared/STYLE.md).
# Dependency order: common <- io, learn, map <- query <- sim (sim uses map for routes);
# pgo (pose graphs) and mcl (particle filter) build on map and learn; nav (active
# navigation) on mcl, query and sim; policy (learned navigation policies, the only
# library that links libtorch) on nav.
add_library(flatvpr_common INTERFACE)
add_library(flatvpr::common ALIAS flatvpr_common)
target_include_directories(flatvpr_common INTERFACE ${PROJECT_SOURCE_DIR})
target_link_libraries(flatvpr_common INTERFACE Eigen3::Eigen absl::status absl::statusor absl::strings
  absl::str_format)

foreach(module learn map query sim io pgo mcl em nav policy)
  if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/${module}/CMakeLists.txt)
    add_subdirectory(${module})
  endif()
endforeach()
