# ship_server restarts in the middle of the paper scenario driven by
# ship_sim --server --realtime_factor=100 (tests/run_restart_test.sh): a
# graceful restart (SIGTERM + a new server on the same port and --state_dir)
# must be bumpless (the report equals an uninterrupted run's to 1e-9), and
# after kill -9 (snapshots every 0.1 s: see the script) the run must complete
# with a position RMS within 2x.
if(TARGET ship_server AND TARGET ship_sim)
  foreach(mode graceful kill)
    add_test(NAME server_restart_${mode}
      COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/run_restart_test.sh
        $<TARGET_FILE:ship_server> $<TARGET_FILE:ship_sim>
        ${PROJECT_SOURCE_DIR}/sim/scenarios/paper.textproto ${mode})
  endforeach()
  set_tests_properties(server_restart_graceful server_restart_kill
    PROPERTIES LABELS service TIMEOUT 300)
endif()
