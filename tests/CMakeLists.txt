# Every tests/*_test.cc is a GoogleTest binary that links only the layers it
# includes (see shipctl_test_layers below), so a control/ test that reached for
# the service would not link: the build enforces the layering the way
# tests/check_layers.sh checks it in the sources. Tests that need more
# (binaries, servers, Python) register themselves in tests/cmake/*.cmake.
include(GoogleTest)

set(SHIPCTL_TEST_BASE_LIBS GTest::gtest GTest::gmock GTest::gtest_main Threads::Threads)

# shipctl_test_layers(<source> <out-var>): the libraries of the layers whose
# headers <source> includes ("control/...", "shipctl/v1/...", "server/..."), or
# that a tests/testing/ fixture it includes needs.
function(shipctl_test_layers src out)
  file(STRINGS ${src} incs REGEX "^#include \"(common|control|config|session|sim|client|server|shipctl|grpc/health|google/protobuf|tests/testing)/")
  set(libs)
  foreach(inc ${incs})
    if(inc MATCHES "\"control/")
      list(APPEND libs shipctl_control)
    elseif(inc MATCHES "\"config/")
      list(APPEND libs shipctl_config)
    elseif(inc MATCHES "\"session/")
      list(APPEND libs shipctl_session)
    elseif(inc MATCHES "\"sim/")
      list(APPEND libs shipctl_sim)
    elseif(inc MATCHES "\"client/")
      list(APPEND libs shipctl_client)
    elseif(inc MATCHES "\"server/")
      list(APPEND libs shipctl_service)
    elseif(inc MATCHES "\"shipctl/sim/")
      list(APPEND libs shipctl_sim_proto)
    elseif(inc MATCHES "\"shipctl/")
      list(APPEND libs shipctl_proto)
    elseif(inc MATCHES "\"common/log\\.h")
      list(APPEND libs shipctl_log)
    elseif(inc MATCHES "\"common/(channel_credentials|health_check|status_mapping)")
      list(APPEND libs shipctl_common_grpc)
    elseif(inc MATCHES "\"common/")
      list(APPEND libs shipctl_common)
    elseif(inc MATCHES "\"grpc/health/")
      list(APPEND libs shipctl_health_proto)
    elseif(inc MATCHES "\"google/protobuf/")
      list(APPEND libs protobuf::libprotobuf)
    elseif(inc MATCHES "\"tests/testing/")
      list(APPEND libs shipctl_testing)
    endif()
  endforeach()
  list(REMOVE_DUPLICATES libs)
  set(${out} ${libs} PARENT_SCOPE)
endfunction()

if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/testing/CMakeLists.txt)
  add_subdirectory(testing)
endif()

# Tests of the gRPC service and of concurrency: also run under TSan (.ci/run).
set(SHIPCTL_SERVICE_TEST_PATTERN "service|server|concurrency|client|session_manager|session_store|rpc_executor")

# Heap-allocation counting. It replaces malloc for the whole process, so it is
# linked only into the tests that count (an archive alone would not keep it
# out of the others: any earlier object that calls malloc pulls it in).
add_library(shipctl_allocation_counter STATIC testing/allocation_counter.cc)
target_include_directories(shipctl_allocation_counter PUBLIC ${PROJECT_SOURCE_DIR})
set(SHIPCTL_ALLOCATION_COUNTING_TESTS qp_solver_test ekf_observer_test mpc_controller_test
  step_history_test)

file(GLOB test_srcs CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*_test.cc)
foreach(src ${test_srcs})
  get_filename_component(name ${src} NAME_WE)
  add_executable(${name} ${src})
  shipctl_test_layers(${src} layer_libs)
  target_link_libraries(${name} PRIVATE ${SHIPCTL_TEST_BASE_LIBS} ${layer_libs})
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

# The venv the test python_package_install makes, with the shipctl Python package
# (client/python) installed; tests that run Python clients require its fixture
# (tests/cmake/python_client.cmake) and run through run_shipctl_python.sh.
set(SHIPCTL_PYTHON_VENV ${CMAKE_BINARY_DIR}/python-venv)
set(SHIPCTL_PYTHON_FIXTURE shipctl_python)
set(SHIPCTL_RUN_PYTHON ${CMAKE_CURRENT_SOURCE_DIR}/run_shipctl_python.sh ${SHIPCTL_PYTHON_VENV})

file(GLOB extra_tests CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/cmake/*.cmake)
foreach(f ${extra_tests})
  include(${f})
endforeach()
