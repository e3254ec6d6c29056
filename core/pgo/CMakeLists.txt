# Planar pose-graph optimization (DESIGN.md §7). CHOLMOD (SuiteSparse) is an
# optional linear solver, used when found at configure time.
option(FLATVPR_PGO_USE_CHOLMOD "Use SuiteSparse CHOLMOD in the pose-graph solver when found" ON)

flatvpr_library(NAME pgo
  SOURCES se2.cc pose_graph.cc residuals.cc robust_kernel.cc pose_graph_solver.cc loop_closure.cc
          initialization.cc trajectory_error.cc loop_proposals.cc
  PUBLIC_DEPS flatvpr::query
  PRIVATE_DEPS flatvpr::map absl::str_format)

if(FLATVPR_PGO_USE_CHOLMOD)
  find_path(FLATVPR_CHOLMOD_INCLUDE_DIR cholmod.h PATH_SUFFIXES suitesparse)
  find_library(FLATVPR_CHOLMOD_LIBRARY cholmod)
  find_library(FLATVPR_SUITESPARSECONFIG_LIBRARY suitesparseconfig)
  if(FLATVPR_CHOLMOD_INCLUDE_DIR AND FLATVPR_CHOLMOD_LIBRARY AND FLATVPR_SUITESPARSECONFIG_LIBRARY)
    message(STATUS "flatvpr::pgo: CHOLMOD found (${FLATVPR_CHOLMOD_LIBRARY})")
    target_include_directories(flatvpr_pgo SYSTEM PRIVATE ${FLATVPR_CHOLMOD_INCLUDE_DIR})
    target_link_libraries(flatvpr_pgo PRIVATE ${FLATVPR_CHOLMOD_LIBRARY}
                          ${FLATVPR_SUITESPARSECONFIG_LIBRARY})
    target_compile_definitions(flatvpr_pgo PRIVATE FLATVPR_PGO_HAVE_CHOLMOD=1)
  else()
    message(STATUS "flatvpr::pgo: CHOLMOD not found; SimplicialLDLT only")
  endif()
endif()
