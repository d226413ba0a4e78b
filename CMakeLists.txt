cmake_minimum_required(VERSION 3.25)
project(dvanet_cl VERSION 2.1.0 LANGUAGES C CXX)

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE RelWithDebInfo)
endif()

option(DVANET_BUILD_TESTS "Build the doctest suite" ON)
option(DVANET_SANITIZE "Build with AddressSanitizer and UndefinedBehaviorSanitizer" OFF)
option(DVANET_TSAN "Build with ThreadSanitizer" OFF)
option(DVANET_FUZZ "Build the libFuzzer targets of fuzz/ (needs clang)" OFF)
option(DVANET_BUILD_BENCH "Build the benchmark programs of bench/ (dvanet_bench, op_conv3d, op_layers, clblast_sgemm)" ON)
if(DVANET_SANITIZE)
  add_compile_options(-fsanitize=address,undefined -fno-omit-frame-pointer -fno-sanitize-recover=undefined)
  add_link_options(-fsanitize=address,undefined)
endif()
if(DVANET_TSAN)
  add_compile_options(-fsanitize=thread -fno-omit-frame-pointer)
  add_link_options(-fsanitize=thread)
endif()

find_package(OpenCL REQUIRED)
find_package(CLBlast REQUIRED)
find_package(OpenCV REQUIRED COMPONENTS core imgproc imgcodecs calib3d videoio)
include(GNUInstallDirs)

# --- OpenCL kernels, embedded as raw strings (rebuilt when any cl/*.cl changes) ---
file(GLOB DVANET_CL_SOURCES CONFIGURE_DEPENDS ${CMAKE_SOURCE_DIR}/cl/*.cl)
set(DVANET_GEN_DIR ${CMAKE_BINARY_DIR}/generated)
string(REPLACE ";" "|" _cl_list "${DVANET_CL_SOURCES}")
add_custom_command(
  OUTPUT ${DVANET_GEN_DIR}/embedded_sources.cpp
  COMMAND ${CMAKE_COMMAND} -DOUT=${DVANET_GEN_DIR}/embedded_sources.cpp "-DSOURCES=${_cl_list}"
          -P ${CMAKE_SOURCE_DIR}/cmake/embed_cl.cmake
  DEPENDS ${DVANET_CL_SOURCES} ${CMAKE_SOURCE_DIR}/cmake/embed_cl.cmake
  COMMENT "Embedding OpenCL kernels"
  VERBATIM)

# --- the libraries (public libdvanet, internal dvanet_internal) and the apps: cmake/dvanet_library.cmake ---
include(${CMAKE_SOURCE_DIR}/cmake/dvanet_library.cmake)

# --- Python package (issue 13): the extension module dvanet._dvanet, built by `pip install .`
# (pyproject.toml turns this on and builds only its target). It links its own -fPIC static copy of
# the library's sources (the engine and the tools' code), so it does not depend on how the `dvanet`
# target is built.
set(DVANET_LIB_SOURCES ${DVANET_CORE_SOURCES} ${DVANET_TOOLS_SOURCES})
list(REMOVE_ITEM DVANET_LIB_SOURCES ${DVANET_GEN_DIR}/embedded_sources.cpp)
option(DVANET_BUILD_PYTHON "Build the Python extension module (python/CMakeLists.txt)" OFF)
if(DVANET_BUILD_PYTHON)
  add_subdirectory(python)
endif()

# Every apps/<name>.cpp is one executable, with the sources of apps/<name>/ if any; all are installed.
# dvanet_tune uses internal namespaces and links the internal library, the others the public one.
file(GLOB DVANET_APPS CONFIGURE_DEPENDS ${CMAKE_SOURCE_DIR}/apps/*.cpp)
set(DVANET_INSTALLED_APPS "")
foreach(app_src IN LISTS DVANET_APPS)
  get_filename_component(app ${app_src} NAME_WE)
  set(_internal OFF)
  if(app STREQUAL "dvanet_tune")
    set(_internal ON)
  endif()
  dvanet_add_app(${app} ${app_src} ${_internal})
  list(APPEND DVANET_INSTALLED_APPS ${app})
endforeach()

# --- bench ---
file(GLOB DVANET_BENCH CONFIGURE_DEPENDS ${CMAKE_SOURCE_DIR}/bench/*.cpp)
# bench/device_check.cpp is the GPU check bundle's program (bench/make_device_bundle.sh): it links only
# the public library (plus src/io/npy.cpp, which needs nothing else), so its closure stays small.
list(FILTER DVANET_BENCH EXCLUDE REGEX "/device_check\\.cpp$")
add_executable(device_check ${CMAKE_SOURCE_DIR}/bench/device_check.cpp ${CMAKE_SOURCE_DIR}/src/io/npy.cpp)
target_link_libraries(device_check PRIVATE dvanet)
target_include_directories(device_check PRIVATE ${CMAKE_SOURCE_DIR}/src)
# (No test runs them: the sanitizer builds of .ci/run leave them out.)
if(NOT DVANET_BUILD_BENCH)
  set(DVANET_BENCH "")
endif()
foreach(b_src IN LISTS DVANET_BENCH)
  get_filename_component(b ${b_src} NAME_WE)
  add_executable(${b} ${b_src})
  target_link_libraries(${b} PRIVATE dvanet_internal)
  target_include_directories(${b} PRIVATE ${CMAKE_SOURCE_DIR}/src ${CMAKE_SOURCE_DIR}/apps)  # apps/cli_util.hpp
endforeach()

# --- tests: every tests/test_<name>.cpp is one doctest executable and one CTest test ---
if(DVANET_BUILD_TESTS)
  find_package(doctest REQUIRED)
  enable_testing()
  # The test suite's own OpenCL programs (tests/cl/*.cl), embedded into the test main library only.
  file(GLOB DVANET_TEST_CL_SOURCES CONFIGURE_DEPENDS ${CMAKE_SOURCE_DIR}/tests/cl/*.cl)
  string(REPLACE ";" "|" _test_cl_list "${DVANET_TEST_CL_SOURCES}")
  add_custom_command(
    OUTPUT ${DVANET_GEN_DIR}/test_program_sources.cpp
    COMMAND ${CMAKE_COMMAND} -DOUT=${DVANET_GEN_DIR}/test_program_sources.cpp "-DSOURCES=${_test_cl_list}"
            -DFUNC=test_program_sources -P ${CMAKE_SOURCE_DIR}/cmake/embed_cl.cmake
    DEPENDS ${DVANET_TEST_CL_SOURCES} ${CMAKE_SOURCE_DIR}/cmake/embed_cl.cmake
    COMMENT "Embedding the test suite's OpenCL kernels"
    VERBATIM)
  add_library(dvanet_test_main STATIC ${CMAKE_SOURCE_DIR}/tests/doctest_main.cpp
              ${DVANET_GEN_DIR}/test_program_sources.cpp)
  target_link_libraries(dvanet_test_main PUBLIC doctest::doctest dvanet_internal)
  target_include_directories(dvanet_test_main PUBLIC ${CMAKE_SOURCE_DIR}/src ${CMAKE_SOURCE_DIR}/tests)
  target_compile_definitions(dvanet_test_main PUBLIC
    DVANET_TEST_DATA_DIR="${CMAKE_SOURCE_DIR}/tests/data"
    DVANET_BINARY_DIR="${CMAKE_BINARY_DIR}")
  file(GLOB DVANET_TESTS CONFIGURE_DEPENDS ${CMAKE_SOURCE_DIR}/tests/test_*.cpp)
  foreach(t_src IN LISTS DVANET_TESTS)
    get_filename_component(t ${t_src} NAME_WE)
    add_executable(${t} ${t_src})
    target_link_libraries(${t} PRIVATE dvanet_test_main)
    add_test(NAME ${t} COMMAND ${t})
    # Hermetic: a tuning file left by dvanet_tune on this machine must not change the tested tiles
    # (test_tuning sets Settings::tuning_file itself where it loads files).
    set_tests_properties(${t} PROPERTIES TIMEOUT 900 LABELS unit ENVIRONMENT "DVANET_TUNING=off")
  endforeach()
  # The soak (hundreds of pairs through one Model, about 100 s on PoCL, 2 cores): also `ctest -L soak`.
  if(TEST test_soak)
    set_tests_properties(test_soak PROPERTIES LABELS "unit;soak")
  endif()
  # Test-only helpers that live under tests/ (e.g. CLI tests run the built apps).
  if(EXISTS ${CMAKE_SOURCE_DIR}/tests/CMakeLists.txt)
    add_subdirectory(tests)
  endif()
endif()

# --- libFuzzer targets (fuzz/README.md) ---
if(DVANET_FUZZ)
  add_subdirectory(fuzz)
endif()

# --- install rules, CMake/pkg-config package files, the Debian package ---
include(${CMAKE_SOURCE_DIR}/cmake/dvanet_install.cmake)
include(${CMAKE_SOURCE_DIR}/cmake/dvanet_package.cmake)
