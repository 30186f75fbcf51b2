# shipctl_testing: fixtures shared by the tests (requests, a real redis-server, child
# processes of the real binaries). A test that
# includes "tests/testing/..." links it. temp_dir.h is header-only;
# allocation_counter.cc replaces malloc for the whole process, so it is its own
# library (tests/CMakeLists.txt), linked only into the tests that count.
add_library(shipctl_testing STATIC requests.cc redis_server.cc server_process.cc)
target_include_directories(shipctl_testing PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(shipctl_testing PUBLIC shipctl_proto absl::status absl::statusor absl::strings)
