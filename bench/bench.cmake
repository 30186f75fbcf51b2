# Benchmarks: ship_bench (Google Benchmark over the control library,
# replaying recorded closed loops of the paper scenario) and ship_load (a gRPC
# load generator for ship_server). Included from bench/CMakeLists.txt.
# docs/performance.md has the figures; scripts/bench.sh produces them.
if(NOT TARGET shipctl_sim)
  return()
endif()

add_library(shipctl_bench_common STATIC ${CMAKE_CURRENT_SOURCE_DIR}/closed_loop.cc)
target_link_libraries(shipctl_bench_common PUBLIC shipctl_sim shipctl_session shipctl_control)
target_compile_definitions(shipctl_bench_common PRIVATE SHIPCTL_SOURCE_DIR="${PROJECT_SOURCE_DIR}")

if(SHIPCTL_BUILD_BENCH)
  add_executable(ship_bench ${CMAKE_CURRENT_SOURCE_DIR}/ship_bench.cc)
  target_link_libraries(ship_bench PRIVATE shipctl_bench_common shipctl_common benchmark::benchmark)
endif()

if(TARGET shipctl_client)
  add_executable(ship_load
    ${CMAKE_CURRENT_SOURCE_DIR}/ship_load_main.cc
    ${CMAKE_CURRENT_SOURCE_DIR}/load_driver.cc
    ${CMAKE_CURRENT_SOURCE_DIR}/proc_stats.cc)
  target_link_libraries(ship_load PRIVATE shipctl_bench_common shipctl_client
    absl::flags absl::flags_parse absl::flags_usage absl::strings absl::str_format absl::time
    absl::synchronization Threads::Threads)
endif()
