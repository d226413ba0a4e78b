# Test-only wiring (included from the top-level CMakeLists.txt when DVANET_BUILD_TESTS is on).

# test_cli runs the built dvanet_cl as a separate process on the example images.
if(TARGET test_cli AND TARGET dvanet_cl)
  target_compile_definitions(test_cli PRIVATE
    DVANET_CLI_PATH="$<TARGET_FILE:dvanet_cl>"
    DVANET_EXAMPLES_DIR="${CMAKE_SOURCE_DIR}/examples")
  add_dependencies(test_cli dvanet_cl)
endif()

# test_tuning runs the built dvanet_tune (the autotuner) on --quick shapes.
if(TARGET test_tuning AND TARGET dvanet_tune)
  target_compile_definitions(test_tuning PRIVATE DVANET_TUNE_EXE="$<TARGET_FILE:dvanet_tune>")
  add_dependencies(test_tuning dvanet_tune)
endif()

# test_kernels_small (every kernel on tiny shapes vs CPU references) also runs under oclgrind, a strict
# interpreter of the OpenCL standard; its reports (out-of-bounds accesses, data races, divergent
# barriers, API misuse, uninitialized values) go to stderr and fail the test through
# FAIL_REGULAR_EXPRESSION on their markers, and the values must still meet the PoCL tolerances.
# Two runs (label `oclgrind`; part of the plain ctest run whenever oclgrind is installed):
#   oclgrind_kernels         --check-api --data-races on the kernels as compiled normally (-O2);
#   oclgrind_kernels_uninit  + --uninitialized, kernels built with -cl-opt-disable: oclgrind 21.10's
#     uninitialized-value plugin aborts a work-item on the `freeze` instruction that LLVM's optimizer
#     emits (seen in attn_window and pack_pixels), so that check needs unoptimized code; and with
#     DVANET_CL_DEFER_RELEASE=1, because the same plugin loses track of a buffer slot that is freed
#     and reused for a larger buffer (then reports every read of it; see runtime/settings.hpp).
# The on-disk program cache is off: every program is compiled by oclgrind's own compiler.
find_program(DVANET_OCLGRIND oclgrind)
if(TARGET test_kernels_small)
  if(DVANET_OCLGRIND)
    set(_og_fail "Invalid (read|write)|data race|[Uu]ninitiali[sz]ed|divergence|OpenCL runtime error|Kernel: |Entity: |OCLGRIND FATAL")
    add_test(NAME oclgrind_kernels
             COMMAND ${DVANET_OCLGRIND} --check-api --data-races $<TARGET_FILE:test_kernels_small>)
    set_tests_properties(oclgrind_kernels PROPERTIES LABELS oclgrind TIMEOUT 900
      ENVIRONMENT "DVANET_CL_CACHE_DIR=off;DVANET_TEST_DEVICE=0" FAIL_REGULAR_EXPRESSION "${_og_fail}")
    add_test(NAME oclgrind_kernels_uninit
             COMMAND ${DVANET_OCLGRIND} --check-api --data-races --uninitialized --build-options -cl-opt-disable
                     $<TARGET_FILE:test_kernels_small>)
    set_tests_properties(oclgrind_kernels_uninit PROPERTIES LABELS oclgrind TIMEOUT 900
      ENVIRONMENT "DVANET_CL_CACHE_DIR=off;DVANET_TEST_DEVICE=0;DVANET_CL_DEFER_RELEASE=1"
      FAIL_REGULAR_EXPRESSION "${_og_fail}")
  else()
    message(STATUS "oclgrind not found: the oclgrind_kernels tests (label oclgrind) are not registered")
  endif()
endif()

# test_faults also drives dvanet_cl (DVANET_FAULT_INJECT: exit 3, no output files).
if(TARGET test_faults AND TARGET dvanet_cl)
  target_compile_definitions(test_faults PRIVATE DVANET_CLI_PATH="$<TARGET_FILE:dvanet_cl>")
  add_dependencies(test_faults dvanet_cl)
endif()
