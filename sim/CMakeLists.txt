# shipctl_sim: the world (plant, disturbances, sensors), scenarios, metrics
# and the closed-loop runner. *_main.cc files are binaries, not library code.
file(GLOB sim_srcs CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cc)
list(FILTER sim_srcs EXCLUDE REGEX "_main\\.cc$")
if(sim_srcs)
  add_library(shipctl_sim STATIC ${sim_srcs})
  target_link_libraries(shipctl_sim PUBLIC shipctl_common shipctl_control shipctl_config shipctl_session shipctl_sim_proto
    absl::status absl::statusor absl::strings absl::str_format)
  if(TARGET shipctl_client)
    target_link_libraries(shipctl_sim PUBLIC shipctl_client)
  endif()
endif()
if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/ship_sim_main.cc)
  add_executable(ship_sim ship_sim_main.cc)
  target_link_libraries(ship_sim PRIVATE shipctl_sim shipctl_common absl::flags absl::flags_parse absl::flags_usage)
  target_compile_definitions(ship_sim PRIVATE SHIPCTL_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
endif()
