# Every tests/*_test.cc is a GoogleTest binary linked against all of the
# project's libraries that exist. Tests that need more (binaries, servers,
# Python) register themselves in tests/cmake/*.cmake.
include(GoogleTest)

set(SHIPCTL_TEST_LIBS GTest::gtest GTest::gmock GTest::gtest_main Threads::Threads)
foreach(lib shipctl_control shipctl_config shipctl_session shipctl_sim_proto shipctl_sim shipctl_service shipctl_client)
  if(TARGET ${lib})
    list(APPEND SHIPCTL_TEST_LIBS ${lib})
  endif()
endforeach()

# Tests of the gRPC service and of concurrency: also run under TSan (.ci/run).
set(SHIPCTL_SERVICE_TEST_PATTERN "service|server|concurrency|client|session_manager")

# Heap-allocation counting. It replaces malloc for the whole process, so it is
# linked only into the tests that count (an archive alone would not keep it
# out of the others: any earlier object that calls malloc pulls it in).
add_library(shipctl_allocation_counter STATIC allocation_counter.cc)
target_include_directories(shipctl_allocation_counter PUBLIC ${PROJECT_SOURCE_DIR})
set(SHIPCTL_ALLOCATION_COUNTING_TESTS qp_solver_test ekf_observer_test mpc_controller_test)

file(GLOB test_srcs CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*_test.cc)
foreach(src ${test_srcs})
  get_filename_component(name ${src} NAME_WE)
  add_executable(${name} ${src})
  target_link_libraries(${name} PRIVATE ${SHIPCTL_TEST_LIBS})
  if(name IN_LIST SHIPCTL_ALLOCATION_COUNTING_TESTS)
    target_link_libraries(${name} PRIVATE shipctl_allocation_counter)
  endif()
  target_compile_definitions(${name} PRIVATE
    SHIPCTL_SOURCE_DIR="${PROJECT_SOURCE_DIR}" SHIPCTL_BINARY_DIR="${PROJECT_BINARY_DIR}")
  set(labels unit)
  if(name MATCHES "${SHIPCTL_SERVICE_TEST_PATTERN}")
    set(labels service)
  endif()
  gtest_discover_tests(${name} DISCOVERY_MODE PRE_TEST PROPERTIES LABELS "${labels}" TIMEOUT 600)
endforeach()

file(GLOB extra_tests CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/cmake/*.cmake)
foreach(f ${extra_tests})
  include(${f})
endforeach()
