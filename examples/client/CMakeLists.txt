# A separate project that uses an installed shipctl (cmake --install):
#   cmake -S examples/client -B build-example -DCMAKE_PREFIX_PATH=/opt/shipctl
#   cmake --build build-example && build-example/example_client 127.0.0.1:50051
cmake_minimum_required(VERSION 3.22)
project(shipctl_example_client LANGUAGES CXX)
set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)

find_package(shipctl 0.1 CONFIG REQUIRED)
add_executable(example_client example_client.cc)
target_link_libraries(example_client PRIVATE shipctl::client)
