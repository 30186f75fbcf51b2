# Smoke runs of the benchmark binaries, so that they keep working:
# ship_bench on a few cheap benchmarks with a tiny minimum time (fails on any
# benchmark error), and ship_load for 2 s against a ship_server it starts on
# 127.0.0.1:0 (fails on any RPC error or when no step completes).
if(TARGET ship_bench)
  add_test(NAME bench_smoke_ship_bench
    COMMAND ship_bench --benchmark_min_time=0.01
      "--benchmark_filter=^BM_(ControllerStep/ltv/5|QpSolve/hot/20|GaSolve/20/nc1|EkfUpdate|StepReplyParse)$")
  set_tests_properties(bench_smoke_ship_bench PROPERTIES LABELS unit TIMEOUT 300)
endif()
if(TARGET ship_load AND TARGET ship_server)
  add_test(NAME bench_smoke_ship_load
    COMMAND ship_load --spawn_server=$<TARGET_FILE:ship_server> --sessions=4 --rate_hz=20
      --duration_s=2 --mode=stream
      --report_json=${CMAKE_CURRENT_BINARY_DIR}/bench_smoke_ship_load.json)
  set_tests_properties(bench_smoke_ship_load PROPERTIES LABELS service TIMEOUT 120)
  add_test(NAME bench_smoke_ship_load_unary
    COMMAND ship_load --spawn_server=$<TARGET_FILE:ship_server> --sessions=4 --rate_hz=20
      --duration_s=2 --mode=unary)
  set_tests_properties(bench_smoke_ship_load_unary PROPERTIES LABELS service TIMEOUT 120)
endif()
