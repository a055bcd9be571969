# Protobuf schemas of the configuration. The DDS types of colon3r_messages.idl are compiled by idlc
# in libs/transport (their generated C headers are private to that library).
set(_protos ${CMAKE_CURRENT_SOURCE_DIR}/colon3r_config.proto
            ${CMAKE_CURRENT_SOURCE_DIR}/pipeline_config.proto
            ${CMAKE_CURRENT_SOURCE_DIR}/mapping_config.proto
            ${CMAKE_CURRENT_SOURCE_DIR}/simulator_config.proto
            ${CMAKE_CURRENT_SOURCE_DIR}/checkpoint_manifest.proto)
set(_gen_dir ${CMAKE_CURRENT_BINARY_DIR}/colon3r/idl)
file(MAKE_DIRECTORY ${_gen_dir})
set(_srcs)
foreach(_proto ${_protos})
  get_filename_component(_name ${_proto} NAME_WE)
  list(APPEND _srcs ${_gen_dir}/${_name}.pb.cc ${_gen_dir}/${_name}.pb.h)
  add_custom_command(
    OUTPUT ${_gen_dir}/${_name}.pb.cc ${_gen_dir}/${_name}.pb.h
    COMMAND protobuf::protoc --cpp_out=${_gen_dir} -I ${CMAKE_CURRENT_SOURCE_DIR} ${_proto}
    DEPENDS ${_proto} protobuf::protoc
    COMMENT "protoc ${_name}.proto")
endforeach()
# checkpoint_manifest.proto imports LoraConfig from colon3r_config.proto.
add_custom_command(OUTPUT ${_gen_dir}/checkpoint_manifest.pb.cc APPEND
                   DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/colon3r_config.proto)
# colon3r_config.proto imports PipelineConfig.
add_custom_command(OUTPUT ${_gen_dir}/colon3r_config.pb.cc APPEND
                   DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/pipeline_config.proto
                           ${CMAKE_CURRENT_SOURCE_DIR}/mapping_config.proto)
add_library(colon3r_idl_proto STATIC ${_srcs})
add_library(colon3r::idl_proto ALIAS colon3r_idl_proto)
# Generated code is included as "colon3r/idl/<name>.pb.h".
target_include_directories(colon3r_idl_proto SYSTEM PUBLIC ${CMAKE_CURRENT_BINARY_DIR})
target_link_libraries(colon3r_idl_proto PUBLIC protobuf::libprotobuf)
