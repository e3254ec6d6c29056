if(NOT TARGET flatvpr::client)
  return()
endif()
find_package(Protobuf REQUIRED)
find_package(gRPC CONFIG REQUIRED)
flatvpr_add_test(NAME client_grpc_status_test SOURCES grpc_status_test.cc
  LIBS flatvpr::client LABEL small)
flatvpr_add_test(NAME client_target_test SOURCES target_test.cc
  LIBS flatvpr::client LABEL small)
flatvpr_add_test(NAME client_progress_bar_test SOURCES progress_bar_test.cc
  LIBS flatvpr::client LABEL small)
flatvpr_add_test(NAME client_session_files_test SOURCES session_files_test.cc
  LIBS flatvpr::client flatvpr::io LABEL small)
