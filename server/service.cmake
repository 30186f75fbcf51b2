# The gRPC layer of ship_server: shipctl_service (session manager, the
# ShipControl service, metrics, server assembly) and the binaries ship_server
# and ship_health_probe. Included from server/CMakeLists.txt.

# shipctl_health_proto (grpc.health.v1 messages and stub) is built in common/.

# hiredis (Debian libhiredis-dev): the shared session store on Redis.
find_package(PkgConfig REQUIRED)
pkg_check_modules(HIREDIS REQUIRED IMPORTED_TARGET hiredis)
# civetweb (Debian libcivetweb-dev, under prometheus-cpp's pull library): the
# /metrics HTTP endpoint.
find_package(civetweb CONFIG REQUIRED)

file(GLOB shipctl_service_srcs CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/service/*.cc)
# The live view's page (server/web/live.html) is built into the binary: the
# server needs no files beside it, and the page no network.
set(shipctl_live_html_cc ${CMAKE_CURRENT_BINARY_DIR}/live_html.cc)
add_custom_command(
  OUTPUT ${shipctl_live_html_cc}
  COMMAND ${CMAKE_COMMAND} -DIN=${CMAKE_CURRENT_SOURCE_DIR}/web/live.html
          -DOUT=${shipctl_live_html_cc} -DNAME=kLiveHtml
          -P ${CMAKE_CURRENT_SOURCE_DIR}/web/embed_file.cmake
  DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/web/live.html ${CMAKE_CURRENT_SOURCE_DIR}/web/embed_file.cmake
  COMMENT "Embedding server/web/live.html"
  VERBATIM)
add_library(shipctl_service STATIC ${shipctl_service_srcs} ${shipctl_live_html_cc})
target_include_directories(shipctl_service PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(shipctl_service PUBLIC
  shipctl_session shipctl_proto shipctl_common_grpc shipctl_health_proto shipctl_log
  gRPC::grpc++ gRPC::grpc++_reflection
  prometheus-cpp::core civetweb::civetweb-cpp PkgConfig::HIREDIS
  absl::status absl::statusor absl::strings absl::str_format absl::flat_hash_map absl::time
  Threads::Threads)

add_executable(ship_server ${CMAKE_CURRENT_SOURCE_DIR}/ship_server_main.cc)
target_link_libraries(ship_server PRIVATE shipctl_service shipctl_common
  absl::flags absl::flags_parse absl::flags_usage)

add_executable(ship_health_probe ${CMAKE_CURRENT_SOURCE_DIR}/health_probe_main.cc)
target_link_libraries(ship_health_probe PRIVATE shipctl_client shipctl_common_grpc gRPC::grpc++
  absl::flags absl::flags_parse absl::flags_usage absl::strings absl::time)
