# shipctl_client: C++ client library of shipctl.v1.ShipControl (channels,
# deadlines, retries, reconnecting Control stream). *_main.cc are binaries.
file(GLOB client_srcs CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cc)
list(FILTER client_srcs EXCLUDE REGEX "_main\\.cc$")
add_library(shipctl_client STATIC ${client_srcs})
target_include_directories(shipctl_client PUBLIC $<BUILD_INTERFACE:${PROJECT_SOURCE_DIR}>
  $<INSTALL_INTERFACE:${CMAKE_INSTALL_INCLUDEDIR}/shipctl>)
target_link_libraries(shipctl_client PUBLIC shipctl_common_grpc shipctl_proto gRPC::grpc++ protobuf::libprotobuf
  absl::status absl::statusor absl::strings absl::time absl::random_random absl::flags)

# ship_client: the operator CLI.
add_executable(ship_client ship_client_main.cc)
target_link_libraries(ship_client PRIVATE shipctl_client shipctl_sim_proto absl::flags absl::flags_reflection
  absl::strings absl::time)
