# Security: security_service_test also runs the ship_server binary
# (bad tokens file, TLS flag checks); secure_clients_service runs every client
# against a ship_server with TLS, mTLS and bearer tokens
# (tests/run_secure_clients_test.sh). Both generate certificates with
# scripts/gen-certs.sh (openssl).
if(TARGET security_service_test AND TARGET ship_server)
  target_compile_definitions(security_service_test PRIVATE
    SHIPCTL_SHIP_SERVER_BIN="$<TARGET_FILE:ship_server>")
  add_dependencies(security_service_test ship_server)
endif()
if(TARGET ship_server AND TARGET ship_client AND TARGET ship_load AND TARGET ship_sim AND
   TARGET ship_health_probe)
  add_test(NAME secure_clients_service
    COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/run_secure_clients_test.sh
      $<TARGET_FILE:ship_server> $<TARGET_FILE:ship_client> $<TARGET_FILE:ship_load>
      $<TARGET_FILE:ship_sim> ${SHIPCTL_PYTHON_VENV} ${PROJECT_SOURCE_DIR}
      $<TARGET_FILE:ship_health_probe>)
  set_tests_properties(secure_clients_service PROPERTIES LABELS service TIMEOUT 300
    FIXTURES_REQUIRED ${SHIPCTL_PYTHON_FIXTURE})
endif()
