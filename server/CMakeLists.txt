# The gRPC service (server/service) and the binaries, in service.cmake.
include(${CMAKE_CURRENT_SOURCE_DIR}/service.cmake)
