# ship_sim in-process vs through ship_server: identical metrics.
if(TARGET ship_server AND TARGET ship_sim)
  add_test(NAME sim_remote_equals_in_process
    COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/run_sim_equivalence_test.sh
      $<TARGET_FILE:ship_server> $<TARGET_FILE:ship_sim>
      ${PROJECT_SOURCE_DIR}/sim/scenarios/paper.textproto)
  set_tests_properties(sim_remote_equals_in_process PROPERTIES LABELS service TIMEOUT 300)
endif()
