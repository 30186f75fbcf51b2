# The TSan canary (tests/tsan_canary.cc, docs/tsan-canary.md): in TSan builds
# only, with the suppressions CI uses. A deliberate race in our handler must be
# reported; the same handler with a mutex must not be.
if(SHIPCTL_SANITIZE STREQUAL "thread")
  add_executable(tsan_canary ${CMAKE_CURRENT_SOURCE_DIR}/tsan_canary.cc)
  target_link_libraries(tsan_canary PRIVATE shipctl_proto gRPC::grpc++ Threads::Threads)
  set(canary_env
    "TSAN_OPTIONS=suppressions=${CMAKE_CURRENT_SOURCE_DIR}/tsan.supp halt_on_error=0 exitcode=66 history_size=7")
  add_test(NAME tsan_canary_race_is_reported COMMAND tsan_canary race)
  set_tests_properties(tsan_canary_race_is_reported PROPERTIES
    ENVIRONMENT "${canary_env}"
    PASS_REGULAR_EXPRESSION "ThreadSanitizer: data race.*RacyBump"
    LABELS service TIMEOUT 120)
  add_test(NAME tsan_canary_clean_is_quiet COMMAND tsan_canary clean)
  set_tests_properties(tsan_canary_clean_is_quiet PROPERTIES
    ENVIRONMENT "${canary_env}"
    FAIL_REGULAR_EXPRESSION "ThreadSanitizer"
    LABELS service TIMEOUT 120)
endif()
