# shipctl_session: one controller session at the protobuf level (create,
# step, snapshot, restore), without gRPC or I/O. ship_server hosts it and
# ship_sim --in_process drives it directly, so both run the same code.
file(GLOB session_srcs CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cc)
add_library(shipctl_session STATIC ${session_srcs})
target_include_directories(shipctl_session PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(shipctl_session PUBLIC shipctl_config shipctl_control shipctl_proto
  absl::status absl::statusor absl::strings absl::str_format)
