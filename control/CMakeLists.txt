# shipctl_control: the control math (Eigen + absl status only; no I/O, no
# protobuf, no gRPC; tests/cmake/layers.cmake checks it). Every .cc in this
# folder belongs to it.
file(GLOB control_srcs CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cc)
add_library(shipctl_control STATIC ${control_srcs})
target_include_directories(shipctl_control PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(shipctl_control PUBLIC Eigen3::Eigen absl::status absl::statusor absl::strings)
