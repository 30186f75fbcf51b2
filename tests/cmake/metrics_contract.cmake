# ship_server's /metrics against deploy/grafana/shipctl.json and deploy/prometheus/
# (tests/run_metrics_contract_test.sh, tests/check_metrics_contract.py): promtool check rules
# and check config; a real ship_server with a Redis session store, scraped at start and after a
# short ship_sim --server run; the scrapes pass promtool check metrics, have no NaN and no
# library-internal series, carry shipctl_build_info and the process_* metrics, and export every
# metric the dashboard and the rules query. The canary plants faults in copies of the dashboard,
# the rules and the scrapes the first test kept, and expects the check to name each one.
# Skipped (77) without promtool (Debian package prometheus) or redis-server.
if(TARGET ship_server AND TARGET ship_sim)
  set(metrics_scrapes ${CMAKE_CURRENT_BINARY_DIR}/metrics_contract)
  add_test(NAME metrics_contract
    COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/run_metrics_contract_test.sh ${PROJECT_SOURCE_DIR}
      $<TARGET_FILE:ship_server> $<TARGET_FILE:ship_sim> ${metrics_scrapes})
  add_test(NAME metrics_contract_check_catches_faults
    COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/run_metrics_contract_canary_test.sh ${PROJECT_SOURCE_DIR}
      ${metrics_scrapes})
  set_tests_properties(metrics_contract PROPERTIES FIXTURES_SETUP metrics_scrapes)
  set_tests_properties(metrics_contract_check_catches_faults PROPERTIES
    FIXTURES_REQUIRED metrics_scrapes)
  set_tests_properties(metrics_contract metrics_contract_check_catches_faults PROPERTIES
    LABELS service TIMEOUT 180 SKIP_RETURN_CODE 77)
endif()
