# The C++ client library (typed API over the generated gRPC stubs) and the
# `flatvpr` command-line tool (DESIGN.md §9). The client depends on the API
# (flatvpr::proto) and the core/io file readers only — never on the numerical
# core or storage/.
# Imported targets are directory-scoped: find them here too.
find_package(Protobuf REQUIRED)
find_package(gRPC CONFIG REQUIRED)
find_package(OpenSSL REQUIRED)  # SHA-256 of backups

add_library(flatvpr_client STATIC
  client.cc
  grpc_status.cc
  pose_graph_files.cc
  progress_bar.cc
  session_files.cc
  target.cc)
add_library(flatvpr::client ALIAS flatvpr_client)
target_link_libraries(flatvpr_client
  PUBLIC flatvpr::common flatvpr::io flatvpr::proto flatvpr::grpc_status gRPC::grpc++ absl::statusor absl::time
  PRIVATE flatvpr::warnings absl::str_format absl::strings OpenSSL::Crypto)

add_executable(flatvpr
  flatvpr_main.cc
  cli_commands.cc
  bench_query.cc)
target_link_libraries(flatvpr PRIVATE
  flatvpr::client CLI11::CLI11 nlohmann_json::nlohmann_json absl::str_format flatvpr::warnings)
