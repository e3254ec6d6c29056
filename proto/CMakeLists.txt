# The gRPC API (DESIGN.md §9): C++ messages and stubs for every
# flatvpr/v1/*.proto, as the static library flatvpr::proto, and Python stubs
# for the example client (target flatvpr_python_stubs).
#
# Consumers include the generated headers as
#   #include "flatvpr/v1/maps.grpc.pb.h"
# Generated code is compiled without the project's -Werror and its include
# directory is SYSTEM for consumers.
#
# Imported targets are directory-scoped: a folder that needs more of gRPC
# than flatvpr::proto brings (gRPC::grpc++_reflection, the health service)
# calls find_package(gRPC CONFIG REQUIRED) itself, which works alongside
# this one.
find_package(Protobuf REQUIRED)
find_package(gRPC CONFIG REQUIRED)
if(Protobuf_PROTOC_EXECUTABLE)
  set(FLATVPR_PROTOC ${Protobuf_PROTOC_EXECUTABLE})
else()
  find_program(FLATVPR_PROTOC protoc HINTS /usr/bin REQUIRED)
endif()
find_program(FLATVPR_GRPC_PYTHON_PLUGIN grpc_python_plugin HINTS /usr/bin)

set(FLATVPR_PROTO_FILES
  common
  sessions
  adapters
  maps
  jobs
  queries
  evaluation
  pgo
  localization
  admin
)

set(proto_root ${CMAKE_CURRENT_SOURCE_DIR})
set(gen_root ${CMAKE_CURRENT_BINARY_DIR}/gen)
file(MAKE_DIRECTORY ${gen_root})
set(proto_paths "")
foreach(name ${FLATVPR_PROTO_FILES})
  list(APPEND proto_paths ${proto_root}/flatvpr/v1/${name}.proto)
endforeach()

set(generated_sources "")
foreach(name ${FLATVPR_PROTO_FILES})
  set(src ${proto_root}/flatvpr/v1/${name}.proto)
  set(out ${gen_root}/flatvpr/v1/${name})
  add_custom_command(
    OUTPUT ${out}.pb.cc ${out}.pb.h ${out}.grpc.pb.cc ${out}.grpc.pb.h
    COMMAND ${FLATVPR_PROTOC}
      -I ${proto_root}
      --cpp_out=${gen_root}
      --grpc_out=${gen_root}
      --plugin=protoc-gen-grpc=$<TARGET_FILE:gRPC::grpc_cpp_plugin>
      ${src}
    DEPENDS ${src} ${proto_paths}
    COMMENT "protoc (C++) flatvpr/v1/${name}.proto"
    VERBATIM)
  list(APPEND generated_sources ${out}.pb.cc ${out}.grpc.pb.cc)
endforeach()

add_library(flatvpr_proto STATIC ${generated_sources})
add_library(flatvpr::proto ALIAS flatvpr_proto)
set_target_properties(flatvpr_proto PROPERTIES POSITION_INDEPENDENT_CODE ON)
target_compile_features(flatvpr_proto PUBLIC cxx_std_20)
target_include_directories(flatvpr_proto SYSTEM PUBLIC ${gen_root})
target_link_libraries(flatvpr_proto PUBLIC gRPC::grpc++ protobuf::libprotobuf)

# Python stubs: ${CMAKE_BINARY_DIR}/python/flatvpr/v1/*_pb2{,_grpc}.py, so a
# script with that directory on sys.path does `from flatvpr.v1 import maps_pb2`.
# Generated with the system protoc and grpc_python_plugin (Debian's
# python3-grpc-tools 1.14 bundles a protoc too old for proto3 `optional`);
# grpc_tools is the fallback when the plugin is missing.
set(python_root ${CMAKE_BINARY_DIR}/python)
set(python_outputs "")
foreach(name ${FLATVPR_PROTO_FILES})
  list(APPEND python_outputs
    ${python_root}/flatvpr/v1/${name}_pb2.py
    ${python_root}/flatvpr/v1/${name}_pb2_grpc.py)
endforeach()
if(FLATVPR_GRPC_PYTHON_PLUGIN)
  set(python_generator ${FLATVPR_PROTOC}
    --plugin=protoc-gen-grpc_python=${FLATVPR_GRPC_PYTHON_PLUGIN})
else()
  find_program(FLATVPR_SYSTEM_PYTHON python3 HINTS /usr/bin REQUIRED)
  set(python_generator ${FLATVPR_SYSTEM_PYTHON} -m grpc_tools.protoc)
endif()
add_custom_command(
  OUTPUT ${python_outputs}
  COMMAND ${CMAKE_COMMAND} -E make_directory ${python_root}
  COMMAND ${python_generator}
    -I ${proto_root}
    --python_out=${python_root}
    --grpc_python_out=${python_root}
    ${proto_paths}
  DEPENDS ${proto_paths}
  COMMENT "protoc (Python) flatvpr/v1/*.proto"
  VERBATIM)
add_custom_target(flatvpr_python_stubs ALL DEPENDS ${python_outputs})

# The one absl::Status <-> grpc::Status mapping, shared by the server and the
# client library (our code: compiled with the project's warnings).
add_library(flatvpr_grpc_status STATIC status_mapping.cc)
add_library(flatvpr::grpc_status ALIAS flatvpr_grpc_status)
target_include_directories(flatvpr_grpc_status PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(flatvpr_grpc_status PUBLIC gRPC::grpc++ absl::status PRIVATE flatvpr::warnings)
