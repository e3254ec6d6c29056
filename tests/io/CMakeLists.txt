flatvpr_optional_test(NAME io_npy_test SOURCES npy_test.cc LIBS flatvpr::io)
flatvpr_optional_test(NAME io_csv_test SOURCES csv_test.cc LIBS flatvpr::io)
flatvpr_optional_test(NAME io_nclt_test SOURCES nclt_test.cc LIBS flatvpr::io)
flatvpr_optional_test(NAME io_world_folder_test SOURCES world_folder_test.cc LIBS flatvpr::io flatvpr::sim)
# The NCLT reader is also tested on a real file of ../shared/data/nclt_1hz
# (shared/ sits beside the clone); the test skips when it is absent.
if(TARGET io_nclt_test)
  target_compile_definitions(io_nclt_test PRIVATE FLATVPR_SHARED_DIR="${PROJECT_SOURCE_DIR}/../shared")
endif()
flatvpr_optional_test(NAME io_pose_graph_io_test SOURCES pose_graph_io_test.cc LIBS flatvpr::io flatvpr::pgo)
flatvpr_optional_test(NAME io_svg_plot_test SOURCES svg_plot_test.cc LIBS flatvpr::io)
