# The cluster tests (label `cluster`, tests/cluster/): real redis-server, three ship_server
# replicas sharing it as their session store (--session_store) and haproxy in front
# (tests/cluster/cluster.py), all on free loopback ports. Each drives the paper scenario with
# ship_sim through haproxy at 20x real time (~40 s) while it disturbs the cluster, and the report
# must equal an undisturbed run's (scripts/compare_reports.py) with no step answered later than
# 1 s. Skipped (exit 77) when redis-server or haproxy is not installed.
#   cluster_kill_replicas    kill -9 of each replica in turn, each restarted
#   cluster_rolling_restart  SIGTERM, exit, restart: one replica after the other
#   cluster_scale_out_in     a fourth replica and back to two, on haproxy's runtime API
#   cluster_redis_restart    redis-server restarted under the run; no acknowledged step lost
#   cluster_stale_replica    a stopped replica's late write is fenced (UNAVAILABLE)
if(TARGET ship_server AND TARGET ship_sim AND TARGET ship_client)
  set(cluster_dir ${CMAKE_CURRENT_LIST_DIR}/../cluster)
  foreach(scenario kill_replicas rolling_restart scale_out_in redis_restart stale_replica)
    # stale_replica makes direct calls with the shipctl package: the venv's python.
    set(python /usr/bin/python3)
    if(scenario STREQUAL stale_replica)
      set(python ${SHIPCTL_RUN_PYTHON} python)
    endif()
    add_test(NAME cluster_${scenario}
      COMMAND ${python} ${cluster_dir}/${scenario}.py
        --ship_server=$<TARGET_FILE:ship_server> --ship_sim=$<TARGET_FILE:ship_sim>
        --ship_client=$<TARGET_FILE:ship_client> --source_dir=${PROJECT_SOURCE_DIR})
    set_tests_properties(cluster_${scenario} PROPERTIES
      LABELS cluster TIMEOUT 300 SKIP_RETURN_CODE 77)
  endforeach()
  set_tests_properties(cluster_stale_replica PROPERTIES
    FIXTURES_REQUIRED ${SHIPCTL_PYTHON_FIXTURE})
endif()
