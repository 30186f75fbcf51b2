# cmake --install into a fresh prefix, then examples/client built against it
# and run against the installed ship_server. Not in sanitizer builds: the
# consumer is built without the sanitizer that the installed libraries need.
if(TARGET ship_server AND TARGET shipctl_client AND SHIPCTL_SANITIZE STREQUAL "")
  add_test(NAME install_consumer_builds_and_runs
    COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/run_install_consumer_test.sh ${PROJECT_BINARY_DIR}
      ${PROJECT_SOURCE_DIR})
  set_tests_properties(install_consumer_builds_and_runs PROPERTIES LABELS unit TIMEOUT 600)
endif()
