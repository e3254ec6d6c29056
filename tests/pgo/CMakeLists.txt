flatvpr_optional_test(NAME pgo_se2_test SOURCES se2_test.cc LIBS flatvpr::pgo flatvpr::map)
flatvpr_optional_test(NAME pgo_residuals_test SOURCES residuals_test.cc LIBS flatvpr::pgo flatvpr::map)
flatvpr_optional_test(NAME pgo_robust_kernel_test SOURCES robust_kernel_test.cc LIBS flatvpr::pgo)
flatvpr_optional_test(NAME pgo_pose_graph_test SOURCES pose_graph_test.cc LIBS flatvpr::pgo)
flatvpr_optional_test(NAME pgo_loop_closure_test SOURCES loop_closure_test.cc LIBS flatvpr::pgo)
flatvpr_optional_test(NAME pgo_pose_graph_solver_test SOURCES pose_graph_solver_test.cc LIBS flatvpr::pgo)
# The public 2-D benchmark graphs of ../shared/data/pgo_2d (shared/ sits beside
# the clone); the test skips when they are absent.
flatvpr_optional_test(NAME pgo_real_data_test SOURCES real_data_test.cc LIBS flatvpr::pgo flatvpr::io absl::strings)
if(TARGET pgo_real_data_test)
  target_compile_definitions(pgo_real_data_test PRIVATE FLATVPR_SHARED_DIR="${PROJECT_SOURCE_DIR}/../shared")
endif()
flatvpr_optional_test(NAME pgo_initialization_test SOURCES initialization_test.cc LIBS flatvpr::pgo flatvpr::map)
flatvpr_optional_test(NAME pgo_trajectory_error_test SOURCES trajectory_error_test.cc LIBS flatvpr::pgo)
