# Test-only wiring (included from the top-level CMakeLists.txt when DVANET_BUILD_TESTS is on).

# test_cli runs the built dvanet_cl as a separate process on the example images.
if(TARGET test_cli AND TARGET dvanet_cl)
  target_compile_definitions(test_cli PRIVATE
    DVANET_CLI_PATH="$<TARGET_FILE:dvanet_cl>"
    DVANET_EXAMPLES_DIR="${CMAKE_SOURCE_DIR}/examples")
  add_dependencies(test_cli dvanet_cl)
endif()
