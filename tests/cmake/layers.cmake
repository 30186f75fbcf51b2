# The layering of the sources (tests/check_layers.sh): control/ includes no protobuf,
# gRPC or I/O header; config/ and session/ no gRPC and nothing above them; sim/ and
# bench/ never server/. The canary plants one violation of each rule in a scratch tree.
add_test(NAME layers_are_respected
  COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/check_layers.sh ${PROJECT_SOURCE_DIR})
add_test(NAME layers_check_catches_violations
  COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/run_layers_canary_test.sh ${CMAKE_CURRENT_SOURCE_DIR}/check_layers.sh)
set_tests_properties(layers_are_respected layers_check_catches_violations PROPERTIES LABELS unit TIMEOUT 60)
