# quota_service_test also runs the ship_server binary (the quota flags).
if(TARGET quota_service_test AND TARGET ship_server)
  target_compile_definitions(quota_service_test PRIVATE
    SHIPCTL_SHIP_SERVER_BIN="$<TARGET_FILE:ship_server>")
  add_dependencies(quota_service_test ship_server)
endif()
