# These tests drive the real ship_server and ship_health_probe executables;
# tell them where they are and build them first.
foreach(test server_binary_test listener_limits_server_test)
  if(TARGET ${test} AND TARGET ship_server AND TARGET ship_health_probe)
    target_compile_definitions(${test} PRIVATE
      SHIPCTL_SHIP_SERVER_BIN="$<TARGET_FILE:ship_server>"
      SHIPCTL_HEALTH_PROBE_BIN="$<TARGET_FILE:ship_health_probe>")
    add_dependencies(${test} ship_server ship_health_probe)
  endif()
endforeach()
