# deploy/ (docker compose, the Kubernetes base and overlays, Dockerfiles, haproxy.cfg) against
# the binaries it runs: every flag exists in the binary's --help, the ports agree across the
# files, HAProxy has one server per replica, Redis keeps a fsynced AOF, `haproxy -c` accepts
# haproxy.cfg with each deployment's environment, the overlays render (as `kubectl kustomize`
# does, when installed), probes ask distinct liveness/readiness services, the grace period
# outlasts the drain, images are pinned, prod has PDBs and resources (tests/check_deploy.py). The canary plants faults in a copy of
# deploy/ and expects the check to name each one.
if(TARGET ship_server AND TARGET ship_sim AND TARGET ship_health_probe)
  set(deploy_bins
    --ship_server $<TARGET_FILE:ship_server>
    --ship_sim $<TARGET_FILE:ship_sim>
    --ship_health_probe $<TARGET_FILE:ship_health_probe>)
  add_test(NAME deploy_files_match_binaries
    COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/check_deploy.py
      --source_dir ${PROJECT_SOURCE_DIR} ${deploy_bins})
  add_test(NAME deploy_check_catches_faults
    COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/run_deploy_canary_test.sh ${PROJECT_SOURCE_DIR}
      $<TARGET_FILE:ship_server> $<TARGET_FILE:ship_sim> $<TARGET_FILE:ship_health_probe>)
  set_tests_properties(deploy_files_match_binaries PROPERTIES LABELS unit TIMEOUT 120)
  # Nineteen runs of the check (base and three overlays each).
  set_tests_properties(deploy_check_catches_faults PROPERTIES LABELS unit TIMEOUT 300)
endif()
