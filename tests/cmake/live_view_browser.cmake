# The live view (/live on --metrics_listen) in headless chromium during a paced ship_sim run
# (tests/run_live_view_browser_test.py): the page shows the session's steps, they grow between
# two reads 2 s apart, they are the server's; once the run's steps stop, the same check fails.
# Label browser. Skipped (77) without chromium (Debian package chromium).
if(TARGET ship_server AND TARGET ship_sim)
  add_test(NAME live_view_in_browser
    COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/run_live_view_browser_test.py
      $<TARGET_FILE:ship_server> $<TARGET_FILE:ship_sim> ${PROJECT_SOURCE_DIR})
  set_tests_properties(live_view_in_browser PROPERTIES
    LABELS browser TIMEOUT 120 SKIP_RETURN_CODE 77)
endif()
