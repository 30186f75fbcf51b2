# libFuzzer targets: tests/fuzz (off unless -DSHIPCTL_FUZZ=ON; scripts/fuzz.sh).
add_subdirectory(${CMAKE_CURRENT_LIST_DIR}/../fuzz ${CMAKE_BINARY_DIR}/tests/fuzz)
