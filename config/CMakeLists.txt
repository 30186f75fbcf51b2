# shipctl_config: the configuration layer. Defaults, limits and validation of
# the shipctl.v1 configuration messages and their conversion into control
# library types; used by the session (server and in-process simulator) and by
# the simulator for its plant. Protobuf messages, no gRPC, no I/O.
file(GLOB config_srcs CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cc)
list(FILTER config_srcs EXCLUDE REGEX "_main\\.cc$")
add_library(shipctl_config STATIC ${config_srcs})
target_include_directories(shipctl_config PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(shipctl_config PUBLIC shipctl_control shipctl_proto
  absl::status absl::statusor absl::strings absl::str_format absl::span)

# docs/configuration.md is this program's output (tests/parameters_test.cc
# fails when they differ); `cmake --build build --target update_configuration_doc`
# rewrites it.
add_executable(shipctl_config_reference config_reference_main.cc)
target_link_libraries(shipctl_config_reference PRIVATE shipctl_config)
add_custom_target(update_configuration_doc
  COMMAND shipctl_config_reference ${PROJECT_SOURCE_DIR}/docs/configuration.md
  DEPENDS shipctl_config_reference
  COMMENT "Writing docs/configuration.md from config/parameters.cc")
