# libFuzzer targets (tests/fuzz/README.md; scripts/fuzz.sh builds and runs them):
#   step_fuzzer       bytes -> StepFuzzInput -> a real Session (create, step, update, restore)
#   scenario_fuzzer   bytes -> scenario text -> EffectiveScenario -> BuildWorld -> a short run
#   fuzz_write_seeds  regenerates corpus/step/ from sim/scenarios/
# Off by default; configure with CXX=clang++ -DSHIPCTL_FUZZ=ON -DSHIPCTL_SANITIZE=fuzzer, which
# builds the project's libraries with -fsanitize=fuzzer-no-link,address,undefined.
option(SHIPCTL_FUZZ "Build the libFuzzer targets of tests/fuzz (clang only)" OFF)
if(NOT SHIPCTL_FUZZ)
  return()
endif()
if(NOT CMAKE_CXX_COMPILER_ID STREQUAL "Clang")
  message(FATAL_ERROR "SHIPCTL_FUZZ needs clang: configure with CXX=clang++ (got "
    "${CMAKE_CXX_COMPILER_ID} ${CMAKE_CXX_COMPILER})")
endif()
if(NOT SHIPCTL_SANITIZE STREQUAL "fuzzer")
  message(FATAL_ERROR "SHIPCTL_FUZZ needs -DSHIPCTL_SANITIZE=fuzzer (coverage + ASan + UBSan "
    "in the libraries under test), got SHIPCTL_SANITIZE='${SHIPCTL_SANITIZE}'")
endif()

# The fuzzer's own input message (shipctl.v1.fuzz), importing the API's protos.
set(fuzz_gen ${CMAKE_CURRENT_BINARY_DIR}/gen)
file(MAKE_DIRECTORY ${fuzz_gen})
add_custom_command(
  OUTPUT ${fuzz_gen}/step_fuzz_input.pb.cc ${fuzz_gen}/step_fuzz_input.pb.h
  COMMAND protobuf::protoc
    --proto_path=${CMAKE_CURRENT_SOURCE_DIR}
    --proto_path=${PROJECT_SOURCE_DIR}/proto
    --cpp_out=${fuzz_gen}
    ${CMAKE_CURRENT_SOURCE_DIR}/step_fuzz_input.proto
  DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/step_fuzz_input.proto protobuf::protoc
  COMMENT "protoc step_fuzz_input.proto"
  VERBATIM)
add_library(shipctl_fuzz_proto STATIC ${fuzz_gen}/step_fuzz_input.pb.cc)
target_include_directories(shipctl_fuzz_proto PUBLIC ${fuzz_gen})
target_link_libraries(shipctl_fuzz_proto PUBLIC shipctl_proto)
target_compile_options(shipctl_fuzz_proto PRIVATE -w)

foreach(name step_fuzzer scenario_fuzzer)
  add_executable(${name} ${name}.cc)
  target_compile_options(${name} PRIVATE -fsanitize=fuzzer,address,undefined)
  target_link_options(${name} PRIVATE -fsanitize=fuzzer,address,undefined)
endforeach()
target_link_libraries(step_fuzzer PRIVATE shipctl_session shipctl_fuzz_proto)
target_link_libraries(scenario_fuzzer PRIVATE shipctl_sim)

add_executable(fuzz_write_seeds write_seeds.cc)
target_link_libraries(fuzz_write_seeds PRIVATE shipctl_sim shipctl_fuzz_proto)
