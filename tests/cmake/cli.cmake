# Every binary's command line: --version prints "<binary> <version> (<git
# describe>)" and exits 0, --help documents the exit codes, an unknown flag,
# a bad value or a missing required flag exits 2 (tests/run_cli_check.sh).
set(shipctl_cli_check ${CMAKE_CURRENT_SOURCE_DIR}/run_cli_check.sh)

# shipctl_cli_test(NAME EXPECTED_EXIT STDOUT_REGEX TARGET ARGS...)
function(shipctl_cli_test name expected regex target)
  if(TARGET ${target})
    add_test(NAME cli_${name}
      COMMAND ${shipctl_cli_check} ${expected} ${regex} $<TARGET_FILE:${target}> ${ARGN})
    set_tests_properties(cli_${name} PROPERTIES LABELS unit TIMEOUT 60)
  endif()
endfunction()

string(REPLACE "." "\\." shipctl_version_regex "${PROJECT_VERSION}")
foreach(binary ship_server ship_health_probe ship_client ship_sim ship_load ship_bench ship_identify)
  shipctl_cli_test(${binary}_version 0 "^${binary} ${shipctl_version_regex} \\(.+\\)$"
    ${binary} --version)
  shipctl_cli_test(${binary}_unknown_flag 2 - ${binary} --no_such_flag=1)
  if(NOT binary STREQUAL "ship_bench")  # Google Benchmark prints its own help
    shipctl_cli_test(${binary}_help 0 "exit codes: 0 ok, 1 runtime failure, 2 bad usage"
      ${binary} --help)
  endif()
endforeach()

# Bad values.
shipctl_cli_test(ship_server_bad_value 2 - ship_server --max_sessions=many)
shipctl_cli_test(ship_client_bad_value 2 - ship_client --timeout_s=abc list)
shipctl_cli_test(ship_sim_bad_value 2 - ship_sim --in_process --horizon=x)
shipctl_cli_test(ship_sim_missing_vessel_file 2 - ship_sim --in_process
  --scenario=${PROJECT_SOURCE_DIR}/sim/scenarios/paper.textproto --vessel=/nonexistent/vessel.textproto)
shipctl_cli_test(ship_sim_bad_vessel_file 2 - ship_sim --in_process
  --scenario=${PROJECT_SOURCE_DIR}/sim/scenarios/paper.textproto
  --vessel=${PROJECT_SOURCE_DIR}/sim/scenarios/paper.textproto)
shipctl_cli_test(ship_sim_bad_controller 2 - ship_sim --in_process
  --scenario=${PROJECT_SOURCE_DIR}/sim/scenarios/paper.textproto --controller=pid)
shipctl_cli_test(ship_load_bad_value 2 - ship_load --sessions=x)
shipctl_cli_test(ship_health_probe_bad_value 2 - ship_health_probe --timeout_s=-1)
shipctl_cli_test(ship_server_stray_argument 2 - ship_server extra)
shipctl_cli_test(ship_server_bad_log_level 2 - ship_server --log_level=loud)
shipctl_cli_test(ship_identify_bad_option 2 -
  ship_identify --log=/nonexistent.csv --out=/dev/null --validation_fraction=2)

# Missing required flags.
shipctl_cli_test(ship_client_missing_session 2 - ship_client get)
shipctl_cli_test(ship_client_missing_command 2 - ship_client)
shipctl_cli_test(ship_sim_missing_scenario 2 - ship_sim --in_process)
shipctl_cli_test(ship_identify_missing_log 2 - ship_identify --out=/dev/null)
shipctl_cli_test(ship_load_missing_server 2 - ship_load --duration_s=1)

# --addr still works on the probe (deprecated name of --server): accepted, and
# an unreachable server is a runtime failure (1), not bad usage.
shipctl_cli_test(ship_health_probe_addr_alias 1 "^ERROR " ship_health_probe
  --addr=127.0.0.1:1 --timeout_s=0.2)
shipctl_cli_test(ship_health_probe_unreachable 1 "^ERROR " ship_health_probe
  --server=127.0.0.1:1 --timeout_s=0.2)
