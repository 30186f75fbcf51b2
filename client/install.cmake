# Installation (GNUInstallDirs) and the exported CMake package `shipctl`:
#
#   cmake --install build --prefix /opt/shipctl
#   # in another project:
#   find_package(shipctl CONFIG REQUIRED)      # CMAKE_PREFIX_PATH=/opt/shipctl
#   target_link_libraries(app PRIVATE shipctl::client)
#
# Installed: the binaries; the C++ client library (shipctl::client) with the
# static libraries it is built on (shipctl::proto, shipctl::common,
# shipctl::common_grpc, shipctl::health_proto), their headers under
# include/shipctl/ (so #include "client/ship_control_client.h" and
# "shipctl/v1/control_service.pb.h" work as in the tree); the .proto files;
# the scenario and vessel files. examples/client/ is a consumer.
include(CMakePackageConfigHelpers)

# Components: runtime (what the image and the package ship: the service, its
# probe, the CLI client, the simulator and the identification tool, with the
# scenario and vessel files), bench (ship_load, ship_bench), dev (the client
# library, headers, protos and the CMake package).
foreach(b ship_server ship_health_probe ship_client ship_sim ship_identify)
  if(TARGET ${b})
    install(TARGETS ${b} RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR} COMPONENT runtime)
  endif()
endforeach()
foreach(b ship_load ship_bench)
  if(TARGET ${b})
    install(TARGETS ${b} RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR} COMPONENT bench)
  endif()
endforeach()

set(shipctl_exported shipctl_client shipctl_proto shipctl_common shipctl_common_grpc
  shipctl_health_proto)
set_target_properties(shipctl_client PROPERTIES EXPORT_NAME client)
set_target_properties(shipctl_proto PROPERTIES EXPORT_NAME proto)
set_target_properties(shipctl_common PROPERTIES EXPORT_NAME common)
set_target_properties(shipctl_common_grpc PROPERTIES EXPORT_NAME common_grpc)
set_target_properties(shipctl_health_proto PROPERTIES EXPORT_NAME health_proto)
install(TARGETS ${shipctl_exported} EXPORT shipctlTargets
  ARCHIVE DESTINATION ${CMAKE_INSTALL_LIBDIR} COMPONENT dev)

set(shipctl_include ${CMAKE_INSTALL_INCLUDEDIR}/shipctl)
install(FILES ${PROJECT_SOURCE_DIR}/client/ship_control_client.h
  ${PROJECT_SOURCE_DIR}/client/client_flags.h
  DESTINATION ${shipctl_include}/client COMPONENT dev)
install(DIRECTORY ${PROJECT_SOURCE_DIR}/common/ DESTINATION ${shipctl_include}/common
  COMPONENT dev FILES_MATCHING PATTERN "*.h")
install(DIRECTORY ${PROJECT_BINARY_DIR}/proto/gen/shipctl/v1/ DESTINATION ${shipctl_include}/shipctl/v1
  COMPONENT dev FILES_MATCHING PATTERN "*.pb.h")
install(DIRECTORY ${PROJECT_BINARY_DIR}/common/health_gen/grpc/
  DESTINATION ${shipctl_include}/grpc COMPONENT dev FILES_MATCHING PATTERN "*.pb.h")
install(DIRECTORY ${PROJECT_SOURCE_DIR}/proto/shipctl/v1/
  DESTINATION ${CMAKE_INSTALL_DATADIR}/shipctl/proto/shipctl/v1 COMPONENT dev
  FILES_MATCHING PATTERN "*.proto")
install(DIRECTORY ${PROJECT_SOURCE_DIR}/sim/scenarios/ DESTINATION ${CMAKE_INSTALL_DATADIR}/shipctl/scenarios
  COMPONENT runtime FILES_MATCHING PATTERN "*.textproto")
install(DIRECTORY ${PROJECT_SOURCE_DIR}/sim/vessels/ DESTINATION ${CMAKE_INSTALL_DATADIR}/shipctl/vessels
  COMPONENT runtime FILES_MATCHING PATTERN "*.textproto")

set(shipctl_cmake_dir ${CMAKE_INSTALL_LIBDIR}/cmake/shipctl)
install(EXPORT shipctlTargets NAMESPACE shipctl:: DESTINATION ${shipctl_cmake_dir} COMPONENT dev)
configure_package_config_file(${PROJECT_SOURCE_DIR}/client/shipctlConfig.cmake.in
  ${PROJECT_BINARY_DIR}/shipctlConfig.cmake INSTALL_DESTINATION ${shipctl_cmake_dir})
write_basic_package_version_file(${PROJECT_BINARY_DIR}/shipctlConfigVersion.cmake
  VERSION ${PROJECT_VERSION} COMPATIBILITY SameMinorVersion)
install(FILES ${PROJECT_BINARY_DIR}/shipctlConfig.cmake ${PROJECT_BINARY_DIR}/shipctlConfigVersion.cmake
  DESTINATION ${shipctl_cmake_dir} COMPONENT dev)
