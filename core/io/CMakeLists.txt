flatvpr_library(NAME io
  SOURCES npy.cc csv.cc nclt.cc world_folder.cc binary_file.cc pose_graph_io.cc svg_plot.cc PUBLIC_DEPS flatvpr::pgo)
