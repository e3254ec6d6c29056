# flatvpr-bench: the paper's experiments end to end on a world folder or the
# synthetic world. The protocol itself is a small library so tests can run it.
# Faiss (Debian's libfaiss-dev) is the frontier's peer: linked here only,
# never into the server, the client or core/.
find_package(faiss REQUIRED)
add_library(flatvpr_bench_table STATIC season_table.cc em_experiment.cc mcl_experiment.cc
  nav_experiment.cc route_adapter.cc frontier.cc sequence_protocol.cc)
add_library(flatvpr::bench_table ALIAS flatvpr_bench_table)
target_link_libraries(flatvpr_bench_table
  PUBLIC flatvpr::learn flatvpr::map flatvpr::query flatvpr::em flatvpr::mcl flatvpr::nav flatvpr::policy flatvpr::sim
         flatvpr::io nlohmann_json::nlohmann_json CLI11::CLI11
  PRIVATE faiss flatvpr::warnings)

add_executable(flatvpr-bench flatvpr_bench.cc)
target_link_libraries(flatvpr-bench PRIVATE flatvpr::bench_table flatvpr::sim flatvpr::io
  CLI11::CLI11 flatvpr::warnings)
