# Test-only wiring (included from the top-level CMakeLists.txt when DVANET_BUILD_TESTS is on).

# test_cli runs the built dvanet_cl as a separate process on the example images.
if(TARGET test_cli AND TARGET dvanet_cl)
  target_compile_definitions(test_cli PRIVATE
    DVANET_CLI_PATH="$<TARGET_FILE:dvanet_cl>"
    DVANET_EXAMPLES_DIR="${CMAKE_SOURCE_DIR}/examples")
  add_dependencies(test_cli dvanet_cl)
endif()

# test_cli_stereo, test_rectify, test_video and test_tiles run the built dvanet_cl too (--confidence,
# --min-confidence, --lr-check, --scale; --rectify; --video; --max-memory).
foreach(t test_cli_stereo test_rectify test_video test_tiles)
  if(TARGET ${t} AND TARGET dvanet_cl)
    target_compile_definitions(${t} PRIVATE DVANET_CLI_PATH="$<TARGET_FILE:dvanet_cl>")
    add_dependencies(${t} dvanet_cl)
  endif()
endforeach()

# test_convert runs the built dvanet_convert.
if(TARGET test_convert AND TARGET dvanet_convert)
  target_compile_definitions(test_convert PRIVATE DVANET_CONVERT_EXE="$<TARGET_FILE:dvanet_convert>")
  add_dependencies(test_convert dvanet_convert)
endif()

# test_eval_datasets runs the built dvanet_eval (DVANET_BINARY_DIR/dvanet_eval): building the test
# builds the tool, so that a change to apps/dvanet_eval.cpp (or a mutant of it) is what the test runs.
if(TARGET test_eval_datasets AND TARGET dvanet_eval)
  add_dependencies(test_eval_datasets dvanet_eval)
endif()

# test_device_check runs the built device_check (the GPU check bundle's program, bench/device_check.cpp).
if(TARGET test_device_check AND TARGET device_check)
  target_compile_definitions(test_device_check PRIVATE DVANET_DEVICE_CHECK_EXE="$<TARGET_FILE:device_check>")
  add_dependencies(test_device_check device_check)
endif()

# test_tuning runs the built dvanet_tune (the autotuner) on --quick shapes.
if(TARGET test_tuning AND TARGET dvanet_tune)
  target_compile_definitions(test_tuning PRIVATE DVANET_TUNE_EXE="$<TARGET_FILE:dvanet_tune>")
  add_dependencies(test_tuning dvanet_tune)
endif()

# The whole network as a GPU with 32 KB of local memory runs it (DVANET_LOCAL_MEM_LIMIT: the chunked
# Winograd kernel, direct kernels where no chunk fits), held to the same parity bars as the default run.
if(TARGET test_network)
  add_test(NAME network_gpu_local_32k COMMAND ${CMAKE_SOURCE_DIR}/tests/run_doctest.sh 2 $<TARGET_FILE:test_network>
           ::: "--test-case=official fixture*,end-to-end cases*")
  set_tests_properties(network_gpu_local_32k PROPERTIES TIMEOUT 900 LABELS unit
    ENVIRONMENT "DVANET_TUNING=off;DVANET_LOCAL_MEM_LIMIT=32768")
  # The whole network as an H100's plan builds it (DVANET_DEVICE_PROFILE: every op's GPU form, the
  # interleaved conv3d mapping, the chunked Winograd kernel at 48 KB, the streamed regression, the
  # attention's local-memory form), run on this device, held to the same parity bars.
  add_test(NAME network_gpu_profile_h100 COMMAND ${CMAKE_SOURCE_DIR}/tests/run_doctest.sh 2 $<TARGET_FILE:test_network>
           ::: "--test-case=official fixture*,end-to-end cases*")
  set_tests_properties(network_gpu_profile_h100 PROPERTIES TIMEOUT 900 LABELS unit
    ENVIRONMENT "DVANET_TUNING=off;DVANET_DEVICE_PROFILE=nvidia-h100")
endif()

# The host-side cases of test_network and test_self_test on their own (label asan_subset), for CI's
# ASan stage, which runs these instead of the whole two binaries (their other cases are the network
# on PoCL through every path: kernel time, 180 s of that stage's 311 test-seconds on the 2-core AMD
# EPYC, 2026-12-23): the public API's extra outputs, the profiling tables and the weight list; the
# self-test fixture's parser on hostile files.
# (tests/run_doctest.sh: exactly NCASES cases ran and passed, so a renamed case cannot make the filter
# match nothing, and the process exited 0, so a sanitizer report after doctest's summary fails)
function(dvanet_asan_subset name binary filter ncases)
  if(TARGET ${binary})
    add_test(NAME ${name} COMMAND ${CMAKE_SOURCE_DIR}/tests/run_doctest.sh ${ncases} $<TARGET_FILE:${binary}>
             ::: "--test-case=${filter}")
    set_tests_properties(${name} PROPERTIES TIMEOUT 900 LABELS asan_subset ENVIRONMENT "DVANET_TUNING=off")
  endif()
endfunction()
dvanet_asan_subset(asan_network_api test_network
                   "public API on the official pair*,profiling outputs*,the network's weight list*" 3)
dvanet_asan_subset(asan_self_test_fixture test_self_test "the self-test fixture holds*,self-test fixture parsed*" 2)

# test_kernels_small (every kernel on tiny shapes vs CPU references) also runs under oclgrind, a strict
# interpreter of the OpenCL standard; its reports (out-of-bounds accesses, data races, divergent
# barriers, API misuse, uninitialized values) go to stderr and fail the test through
# FAIL_REGULAR_EXPRESSION on their markers, and the values must still meet the PoCL tolerances.
# CPU-shaped, one run (label `oclgrind`; part of the plain ctest run whenever oclgrind is installed):
#   oclgrind_kernels_uninit  --check-api --data-races --uninitialized, kernels built with -cl-opt-disable: oclgrind 21.10's
#     uninitialized-value plugin aborts a work-item on the `freeze` instruction that LLVM's optimizer
#     emits (seen in attn_window and pack_pixels), so that check needs unoptimized code; and with
#     DVANET_CL_DEFER_RELEASE=1, because the same plugin loses track of a buffer slot that is freed
#     and reused for a larger buffer (then reports every read of it; see runtime/settings.hpp).
#     Without the head-dim-8 attention case: under this plugin at -O0 its 128 -> 384 qkv projection
#     made the case 512 s alone (2026-12-23, 2-core AMD EPYC; the run without it: 94 s); the attention
#     kernel's code is the same at head dim 2 (-DHD sets trip counts), which this run checks masked and
#     unmasked, and the 1x1 conv3d kernel is checked on its own cases; oclgrind_attention_hd8 below
#     runs the case alone with the bounds and API checks.
#   A second run of the same kernels compiled normally (-O2) with only --check-api --data-races was
#   dropped on 2026-12-23 for CI time (114 s of a 2-core CI): its checks are a subset of this run's,
#   on the same source; the optimizer does not add out-of-bounds accesses or races to correct code.
# The on-disk program cache is off: every program is compiled by oclgrind's own compiler.
# DVANET_TEST_DEVICE=oclgrind: the tests select the device by platform name and fail when no
# platform matches, so these runs prove that they ran on oclgrind's platform.
find_program(DVANET_OCLGRIND oclgrind)
if(TARGET test_kernels_small)
  if(DVANET_OCLGRIND)
    set(_og_hd8 "small: windowed attention at head dim 8*")  # the case the costly runs leave out
    set(_og_fail "Invalid (read|write)|data race|[Uu]ninitiali[sz]ed|divergence|OpenCL runtime error|Kernel: |Entity: |OCLGRIND FATAL")
    add_test(NAME oclgrind_kernels_uninit
             COMMAND ${DVANET_OCLGRIND} --check-api --data-races --uninitialized --build-options -cl-opt-disable
                     $<TARGET_FILE:test_kernels_small> "--test-case-exclude=${_og_hd8}")
    set_tests_properties(oclgrind_kernels_uninit PROPERTIES LABELS oclgrind TIMEOUT 900
      ENVIRONMENT "DVANET_CL_CACHE_DIR=off;DVANET_TEST_DEVICE=oclgrind;DVANET_CL_DEFER_RELEASE=1"
      FAIL_REGULAR_EXPRESSION "${_og_fail}")
    # GPU-shaped: the device limits of typical GPUs (48 KB local memory, work-groups up to 1024; and
    # 32 KB / 256), so that the launchers choose what such a GPU would (the chunked Winograd kernel,
    # GPU work-group sizes) and oclgrind checks those paths for races and out-of-bounds accesses.
    # Both without the head-dim-8 attention case, whose 128 -> 384 qkv projection made it ~100 s of
    # each run under --data-races (2-core AMD EPYC, 2026-12-23): the attention kernel runs the same code
    # at head dim 2 (masked and unmasked) in both, and oclgrind_attention_hd8 below runs the case
    # alone with the bounds and API checks (36 s).
    foreach(_gpu "49152;1024" "32768;256")
      list(GET _gpu 0 _lm)
      list(GET _gpu 1 _wg)
      add_test(NAME oclgrind_gpu_${_lm}_${_wg}
               COMMAND ${DVANET_OCLGRIND} --check-api --data-races --local-mem-size ${_lm} --max-wgsize ${_wg}
                       $<TARGET_FILE:test_kernels_small> "--test-case-exclude=${_og_hd8}")
      set_tests_properties(oclgrind_gpu_${_lm}_${_wg} PROPERTIES LABELS oclgrind TIMEOUT 900
        ENVIRONMENT "DVANET_CL_CACHE_DIR=off;DVANET_TEST_DEVICE=oclgrind" FAIL_REGULAR_EXPRESSION "${_og_fail}")
    endforeach()
    # (run_doctest.sh: passes only when that one case ran and the process exited 0)
    add_test(NAME oclgrind_attention_hd8
             COMMAND ${CMAKE_SOURCE_DIR}/tests/run_doctest.sh 1 $<TARGET_FILE:test_kernels_small>
                     ${DVANET_OCLGRIND} --check-api --local-mem-size 32768 --max-wgsize 256 ::: "--test-case=${_og_hd8}")
    set_tests_properties(oclgrind_attention_hd8 PROPERTIES LABELS oclgrind TIMEOUT 600
      ENVIRONMENT "DVANET_CL_CACHE_DIR=off;DVANET_TEST_DEVICE=oclgrind" FAIL_REGULAR_EXPRESSION "${_og_fail}")
    # A small GPU (work-groups of at most 32): the kernels with a fixed GPU work-group (softmax,
    # regression, upsampling, conv2d's 64-item groups, deconv3d) fit it to the device instead of
    # failing the launch.
    add_test(NAME oclgrind_gpu_wg32
             COMMAND ${CMAKE_SOURCE_DIR}/tests/run_doctest.sh 5 $<TARGET_FILE:test_kernels_small>
                     ${DVANET_OCLGRIND} --check-api --max-wgsize 32
                     ::: "--test-case=small: softmax*,small: trilinear*,small: bilinear*,small: conv2d*,small: deconv*")
    set_tests_properties(oclgrind_gpu_wg32 PROPERTIES LABELS oclgrind TIMEOUT 600
      ENVIRONMENT "DVANET_CL_CACHE_DIR=off;DVANET_TEST_DEVICE=oclgrind" FAIL_REGULAR_EXPRESSION "${_og_fail}")
    # fp16 storage (test_precision: every op's half variant, -DDV_HALF=1), GPU-shaped (32 KB / 256:
    # the chunked Winograd kernel and the GPU mappings with half loads and stores). The CPU-shaped run
    # of the same binary was dropped on 2026-12-23 for CI time (520 s of a 2-core CI): a half variant
    # differs from its float one only in common.cl's DV_LD / DV_ST, whose index arithmetic the CPU
    # shapes check in float (oclgrind_kernels_uninit) and whose half forms this run checks.
    # The "device default mapping" conv3d case is left out: on oclgrind (a GPU-type device with dedicated
    # local memory) it resolves to the interleaved mapping, staged, with the head kernel, i.e. the
    # variants of the "interleaved mapping" case that follows it (76 of this run's 678 s). So is the
    # attention block at head dim 8: its 128 -> 384 qkv projection is a half 1x1 conv3d that the conv3d
    # cases check, and the attention kernel's half loads and stores are the same code at head dim 2,
    # which this run checks (mask on and off).
    # run_doctest.sh: the 9 cases ran and passed and the process exited 0 (no `|| true`). The abort at
    # exit once seen here ("corrupted double-linked list" in clReleaseProgram -> LLVM's Module
    # destructor, under oclgrind 21.10) came from OpenCL contexts left to the static destructors;
    # every test process now releases them when the doctest run ends (dvt::at_run_end), and the 9
    # cases run in one process again (115 s instead of 209 s one process per case, AMD EPYC 2026-12-24).
    if(TARGET test_precision)
      add_test(NAME oclgrind_fp16_gpu
               COMMAND ${CMAKE_SOURCE_DIR}/tests/run_doctest.sh 9 $<TARGET_FILE:test_precision>
                       ${DVANET_OCLGRIND} --check-api --data-races --local-mem-size 32768 --max-wgsize 256
                       ::: "--test-case-exclude=fp16 conv3d direct on the device default mapping*,fp16 attention block at head dim 8*")
      set_tests_properties(oclgrind_fp16_gpu PROPERTIES LABELS oclgrind TIMEOUT 1800
        ENVIRONMENT "DVANET_CL_CACHE_DIR=off;DVANET_TEST_DEVICE=oclgrind" FAIL_REGULAR_EXPRESSION "${_og_fail}")
    endif()
    # The canary: the skipped doctest case with a deliberate out-of-bounds read, run alone under
    # oclgrind. It passes only when the output holds oclgrind's report of that read
    # (PASS_REGULAR_EXPRESSION; the exit status is not looked at), so a pass-through "oclgrind", a
    # missing oclgrind platform or a crash all fail it. DVANET_TEST_DEVICE=oclgrind (above too) fails
    # any run that is not on oclgrind's platform.
    add_test(NAME oclgrind_canary
             COMMAND ${DVANET_OCLGRIND} --check-api $<TARGET_FILE:test_kernels_small>
                     --no-skip "--test-case=oclgrind canary*")
    set_tests_properties(oclgrind_canary PROPERTIES LABELS oclgrind TIMEOUT 300
      ENVIRONMENT "DVANET_CL_CACHE_DIR=off;DVANET_TEST_DEVICE=oclgrind"
      PASS_REGULAR_EXPRESSION "Invalid read of size 4 at global memory address[^\n]*\n[ \t]*Kernel: canary")
  else()
    message(STATUS "oclgrind not found: the oclgrind tests (label oclgrind) are not registered")
  endif()
endif()

# test_folder_runs (killed and resumed folder runs) and test_self_test (dvanet_cl --self-test's exit
# codes) drive dvanet_cl too.
foreach(t test_folder_runs test_self_test)
  if(TARGET ${t} AND TARGET dvanet_cl)
    target_compile_definitions(${t} PRIVATE DVANET_CLI_PATH="$<TARGET_FILE:dvanet_cl>")
    add_dependencies(${t} dvanet_cl)
  endif()
endforeach()

# test_faults also drives dvanet_cl (DVANET_FAULT_INJECT: exit 3, no output files).
if(TARGET test_faults AND TARGET dvanet_cl)
  target_compile_definitions(test_faults PRIVATE DVANET_CLI_PATH="$<TARGET_FILE:dvanet_cl>")
  add_dependencies(test_faults dvanet_cl)
endif()

# The Python tests under tools/ (label `python`): they fail when numpy is missing (python3-numpy is a
# declared test dependency); check_official needs PyTorch and is reported as skipped without it.
foreach(pt synth metrics cpu reference)
  add_test(NAME python_${pt} COMMAND ${CMAKE_SOURCE_DIR}/tools/run_python_tests.sh ${pt})
  set_tests_properties(python_${pt} PROPERTIES LABELS python TIMEOUT 600 SKIP_RETURN_CODE 77)
endforeach()
# The generator's tests make their own photographs; with the photograph folder pointing nowhere, a
# test that read Debian's python3-skimage (installed by neither the README nor .ci/run) would fail
# here on every machine, not only on a fresh one.
set_tests_properties(python_synth PROPERTIES ENVIRONMENT "DVANET_SYNTH_PHOTOS=${CMAKE_BINARY_DIR}/no-photographs")
# Every module / data file the suite's Python code needs comes from a package .ci/run installs
# (tools/ci/check_deps.py; --selftest first shows the check can fail).
add_test(NAME ci_dependencies COMMAND /usr/bin/python3 ${CMAKE_SOURCE_DIR}/tools/ci/check_deps.py
         --root ${CMAKE_SOURCE_DIR} --selftest)
set_tests_properties(ci_dependencies PROPERTIES LABELS python TIMEOUT 120)
# The kernel files' helpers are `static inline` and take no restrict parameters (tools/ci/check_cl.py:
# what ptxas and oclgrind refuse otherwise; --selftest first shows the check can fail).
add_test(NAME cl_sources COMMAND /usr/bin/python3 ${CMAKE_SOURCE_DIR}/tools/ci/check_cl.py --selftest)
set_tests_properties(cl_sources PROPERTIES LABELS python TIMEOUT 60)

# libdvanet.so exports only the public API, namespace dvanet:: (label `package`; the install tree and
# the .deb are checked by tools/package/check_install.sh and check_deb.sh, a CI stage). Not in the
# sanitizer builds, whose instrumented library exports the sanitizers' hooks too.
if(BUILD_SHARED_LIBS AND TARGET dvanet AND NOT DVANET_SANITIZE AND NOT DVANET_TSAN)
  add_test(NAME package_exports COMMAND ${CMAKE_SOURCE_DIR}/tools/package/check_exports.sh $<TARGET_FILE:dvanet>)
  set_tests_properties(package_exports PROPERTIES LABELS package TIMEOUT 60)
endif()
