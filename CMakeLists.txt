cmake_minimum_required(VERSION 3.22)
project(shipctl VERSION 0.1.0 LANGUAGES CXX)

set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE RelWithDebInfo CACHE STRING "" FORCE)
endif()

# SHIPCTL_SANITIZE: "" (off), "address" (ASan+UBSan), "thread" (TSan) or "fuzzer" (tests/fuzz).
set(SHIPCTL_SANITIZE "" CACHE STRING "Sanitizer build: '', address, thread or fuzzer")
if(SHIPCTL_SANITIZE STREQUAL "address")
  add_compile_options(-fsanitize=address,undefined -fno-omit-frame-pointer -fno-sanitize-recover=undefined)
  add_link_options(-fsanitize=address,undefined)
elseif(SHIPCTL_SANITIZE STREQUAL "thread")
  add_compile_options(-fsanitize=thread -fno-omit-frame-pointer)
  add_link_options(-fsanitize=thread)
elseif(SHIPCTL_SANITIZE STREQUAL "fuzzer")
  # libFuzzer builds (tests/fuzz, -DSHIPCTL_FUZZ=ON): coverage + ASan + UBSan, clang only.
  if(NOT CMAKE_CXX_COMPILER_ID STREQUAL "Clang")
    message(FATAL_ERROR "SHIPCTL_SANITIZE=fuzzer needs clang (CXX=clang++), not ${CMAKE_CXX_COMPILER_ID}")
  endif()
  add_compile_options(-fsanitize=fuzzer-no-link,address,undefined -fno-omit-frame-pointer -fno-sanitize-recover=undefined)
  add_link_options(-fsanitize=address,undefined)
endif()
add_compile_options(-Wall -Wextra -Wno-unused-parameter)

find_package(Eigen3 3.3 REQUIRED NO_MODULE)
find_package(absl CONFIG REQUIRED)
find_package(Protobuf REQUIRED)
find_package(gRPC CONFIG REQUIRED)
find_package(prometheus-cpp CONFIG REQUIRED)
# The server's logs (common/log.h); Debian's spdlog is built against its libfmt.
find_package(spdlog CONFIG REQUIRED)
find_package(Threads REQUIRED)
include(GNUInstallDirs)

# BUILD_TESTING (CTest's usual name, without its dashboard targets): the
# tests, which need GoogleTest. SHIPCTL_BUILD_BENCH: ship_bench, which needs
# Google Benchmark. With both OFF the server, the client and the simulator
# build with neither.
option(BUILD_TESTING "Build the tests (needs GoogleTest)" ON)
option(SHIPCTL_BUILD_BENCH "Build ship_bench (needs Google Benchmark)" ${BUILD_TESTING})
if(BUILD_TESTING)
  enable_testing()
  find_package(GTest REQUIRED)
endif()
if(SHIPCTL_BUILD_BENCH)
  find_package(benchmark REQUIRED)
endif()

add_subdirectory(common)
add_subdirectory(proto)
add_subdirectory(control)
add_subdirectory(config)
add_subdirectory(session)
add_subdirectory(server)
add_subdirectory(client)
add_subdirectory(sim)
add_subdirectory(bench)
if(BUILD_TESTING)
  add_subdirectory(tests)
endif()
include(client/install.cmake)
# The Debian package (CPack); a tree without deploy/debian (e.g. a container
# build context that copies only the sources) configures without it.
if(EXISTS ${PROJECT_SOURCE_DIR}/deploy/debian/cpack.cmake)
  include(deploy/debian/cpack.cmake)
endif()
