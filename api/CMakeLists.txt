# The wire contract: mocap/v1/*.proto compiled with protoc and grpc_cpp_plugin into one library
# of generated code, mocap_api. Include as "mocap/v1/capture_service.grpc.pb.h".
find_package(Protobuf REQUIRED)
find_package(gRPC CONFIG REQUIRED)
find_program(MOCAP_PROTOC protoc REQUIRED)
find_program(MOCAP_GRPC_CPP_PLUGIN grpc_cpp_plugin REQUIRED)

set(MOCAP_PROTOS mocap/v1/capture_service.proto)
set(MOCAP_API_OUT ${CMAKE_CURRENT_BINARY_DIR}/generated)
file(MAKE_DIRECTORY ${MOCAP_API_OUT})

set(MOCAP_API_SOURCES "")
foreach(proto ${MOCAP_PROTOS})
  get_filename_component(dir ${proto} DIRECTORY)
  get_filename_component(stem ${proto} NAME_WE)
  set(out ${MOCAP_API_OUT}/${dir}/${stem})
  add_custom_command(
    OUTPUT ${out}.pb.cc ${out}.pb.h ${out}.grpc.pb.cc ${out}.grpc.pb.h
    COMMAND ${MOCAP_PROTOC}
      -I ${CMAKE_CURRENT_SOURCE_DIR} -I ${Protobuf_INCLUDE_DIRS}
      --cpp_out=${MOCAP_API_OUT} --grpc_out=${MOCAP_API_OUT}
      --plugin=protoc-gen-grpc=${MOCAP_GRPC_CPP_PLUGIN}
      ${proto}
    DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/${proto}
    WORKING_DIRECTORY ${CMAKE_CURRENT_SOURCE_DIR}
    COMMENT "protoc ${proto}")
  list(APPEND MOCAP_API_SOURCES ${out}.pb.cc ${out}.grpc.pb.cc)
endforeach()

# Generated code is not held to the project's warning flags.
add_library(mocap_api STATIC ${MOCAP_API_SOURCES})
target_include_directories(mocap_api SYSTEM PUBLIC ${MOCAP_API_OUT})
target_link_libraries(mocap_api PUBLIC protobuf::libprotobuf gRPC::grpc++)
# The .proto files, for clients that generate their own stubs (tests/service's Python client).
set(MOCAP_API_PROTO_DIR ${CMAKE_CURRENT_SOURCE_DIR} CACHE INTERNAL "")
