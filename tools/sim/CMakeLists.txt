# flatvpr-sim: generates the synthetic multi-season world into a world folder.
add_executable(flatvpr-sim flatvpr_sim.cc)
target_link_libraries(flatvpr-sim PRIVATE flatvpr::sim flatvpr::io CLI11::CLI11 flatvpr::warnings)
