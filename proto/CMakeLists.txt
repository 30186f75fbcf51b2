# Generates C++ (message + gRPC) and Python stubs from proto/shipctl/**/*.proto.
# Two schemas, two libraries: shipctl_proto is the service API
# (proto/shipctl/v1, package shipctl.v1) that every layer links;
# shipctl_sim_proto is the simulator's files (proto/shipctl/sim/v1,
# package shipctl.sim.v1: scenarios and vessel profiles), which the server
# never links.
set(SHIPCTL_API_PROTOS
  shipctl/v1/types.proto
  shipctl/v1/path.proto
  shipctl/v1/controller.proto
  shipctl/v1/control_service.proto
  shipctl/v1/snapshot.proto
)
set(SHIPCTL_SIM_PROTOS shipctl/sim/v1/scenario.proto shipctl/sim/v1/vessel.proto)
set(GRPC_PROTOS shipctl/v1/control_service.proto)

set(gen_dir ${CMAKE_CURRENT_BINARY_DIR}/gen)
set(py_dir ${CMAKE_BINARY_DIR}/python)
file(MAKE_DIRECTORY ${gen_dir} ${py_dir})

set(py_outputs)
# shipctl_protoc(<protos> <cc-sources-var>): C++ (message, and gRPC for
# GRPC_PROTOS) and Python sources of each file.
function(shipctl_protoc protos srcs_var)
  set(srcs)
  foreach(p ${protos})
    string(REGEX REPLACE "\\.proto$" "" base ${p})
    set(outs ${gen_dir}/${base}.pb.cc ${gen_dir}/${base}.pb.h)
    set(plugin_args)
    set(py_outs ${py_dir}/${base}_pb2.py)
    if(p IN_LIST GRPC_PROTOS)
      list(APPEND outs ${gen_dir}/${base}.grpc.pb.cc ${gen_dir}/${base}.grpc.pb.h)
      list(APPEND py_outs ${py_dir}/${base}_pb2_grpc.py)
      set(plugin_args
        --grpc_out=${gen_dir}
        --plugin=protoc-gen-grpc=$<TARGET_FILE:gRPC::grpc_cpp_plugin>
        --grpc_python_out=${py_dir}
        --plugin=protoc-gen-grpc_python=$<TARGET_FILE:gRPC::grpc_python_plugin>)
    endif()
    add_custom_command(
      OUTPUT ${outs} ${py_outs}
      COMMAND protobuf::protoc
        --proto_path=${CMAKE_CURRENT_SOURCE_DIR}
        --cpp_out=${gen_dir}
        --python_out=${py_dir}
        ${plugin_args}
        ${CMAKE_CURRENT_SOURCE_DIR}/${p}
      DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/${p} protobuf::protoc
      COMMENT "protoc ${p}"
      VERBATIM)
    list(APPEND srcs ${outs})
    list(APPEND py_outputs ${py_outs})
  endforeach()
  set(${srcs_var} ${srcs} PARENT_SCOPE)
  set(py_outputs ${py_outputs} PARENT_SCOPE)
endfunction()

shipctl_protoc("${SHIPCTL_API_PROTOS}" api_srcs)
add_library(shipctl_proto STATIC ${api_srcs})
target_include_directories(shipctl_proto PUBLIC $<BUILD_INTERFACE:${gen_dir}>
  $<INSTALL_INTERFACE:${CMAKE_INSTALL_INCLUDEDIR}/shipctl>)
target_link_libraries(shipctl_proto PUBLIC protobuf::libprotobuf gRPC::grpc++)
# Generated code is not ours to lint.
target_compile_options(shipctl_proto PRIVATE -w)

shipctl_protoc("${SHIPCTL_SIM_PROTOS}" sim_srcs)
add_library(shipctl_sim_proto STATIC ${sim_srcs})
target_link_libraries(shipctl_sim_proto PUBLIC shipctl_proto)
target_compile_options(shipctl_sim_proto PRIVATE -w)

# Python stubs for client/python, generated at build time.
add_custom_target(shipctl_python_stubs ALL DEPENDS ${py_outputs})
