# The public API, compiled once into hazmap::proto for the server and clients.
set(HAZMAP_PROTOS
    ${CMAKE_CURRENT_SOURCE_DIR}/hazmap/v1/common.proto
    ${CMAKE_CURRENT_SOURCE_DIR}/hazmap/v1/session.proto
    ${CMAKE_CURRENT_SOURCE_DIR}/hazmap/v1/job.proto
    ${CMAKE_CURRENT_SOURCE_DIR}/hazmap/v1/map.proto
    ${CMAKE_CURRENT_SOURCE_DIR}/hazmap/v1/planning.proto
    ${CMAKE_CURRENT_SOURCE_DIR}/hazmap/v1/hazard.proto
    ${CMAKE_CURRENT_SOURCE_DIR}/grpc/health/v1/health.proto)
set(HAZMAP_PROTOS ${HAZMAP_PROTOS} PARENT_SCOPE)

set(gen_dir ${CMAKE_CURRENT_BINARY_DIR}/gen)
file(MAKE_DIRECTORY ${gen_dir})
get_target_property(grpc_cpp_plugin gRPC::grpc_cpp_plugin LOCATION)
set(gen_srcs)
foreach(proto ${HAZMAP_PROTOS})
  get_filename_component(stem ${proto} NAME_WE)
  get_filename_component(dir ${proto} DIRECTORY)
  file(RELATIVE_PATH rel_dir ${CMAKE_CURRENT_SOURCE_DIR} ${dir})
  set(out ${gen_dir}/${rel_dir}/${stem})
  add_custom_command(
    OUTPUT ${out}.pb.cc ${out}.pb.h ${out}.grpc.pb.cc ${out}.grpc.pb.h
    COMMAND protobuf::protoc
      --proto_path=${CMAKE_CURRENT_SOURCE_DIR}
      --cpp_out=${gen_dir}
      --grpc_out=${gen_dir}
      --plugin=protoc-gen-grpc=${grpc_cpp_plugin}
      ${proto}
    DEPENDS ${proto} protobuf::protoc
    COMMENT "protoc ${stem}.proto"
    VERBATIM)
  list(APPEND gen_srcs ${out}.pb.cc ${out}.grpc.pb.cc)
endforeach()

add_library(hazmap_proto STATIC ${gen_srcs})
add_library(hazmap::proto ALIAS hazmap_proto)
target_include_directories(hazmap_proto SYSTEM PUBLIC ${gen_dir})
target_link_libraries(hazmap_proto PUBLIC protobuf::libprotobuf gRPC::grpc++)

# Python stubs for the non-C++ client test.
find_program(GRPC_PYTHON_PLUGIN grpc_python_plugin)
if(GRPC_PYTHON_PLUGIN)
  set(py_dir ${CMAKE_BINARY_DIR}/python)
  file(MAKE_DIRECTORY ${py_dir})
  set(py_outs)
  foreach(proto ${HAZMAP_PROTOS})
    get_filename_component(stem ${proto} NAME_WE)
    get_filename_component(dir ${proto} DIRECTORY)
    file(RELATIVE_PATH rel_dir ${CMAKE_CURRENT_SOURCE_DIR} ${dir})
    list(APPEND py_outs ${py_dir}/${rel_dir}/${stem}_pb2.py ${py_dir}/${rel_dir}/${stem}_pb2_grpc.py)
  endforeach()
  add_custom_command(
    OUTPUT ${py_outs}
    COMMAND protobuf::protoc --proto_path=${CMAKE_CURRENT_SOURCE_DIR} --python_out=${py_dir}
      --grpc_out=${py_dir} --plugin=protoc-gen-grpc=${GRPC_PYTHON_PLUGIN} ${HAZMAP_PROTOS}
    DEPENDS ${HAZMAP_PROTOS}
    COMMENT "protoc python stubs"
    VERBATIM)
  add_custom_target(hazmap_proto_python ALL DEPENDS ${py_outs})
endif()
