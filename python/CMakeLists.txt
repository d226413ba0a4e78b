# The Python extension module dvanet._dvanet (issue 13), included from the top-level CMakeLists.txt
# when DVANET_BUILD_PYTHON is on (pyproject.toml does that for `pip install .`).
#
# The module links dvanet_pylib: the library's own sources (DVANET_LIB_SOURCES of the top level)
# compiled again here as a static, position-independent archive. The module therefore carries
# everything it calls (the public API plus the PFM / PNG / image / evaluation code of src/) whatever
# the top-level `dvanet` target is (static, or shared with hidden visibility). Only the module is
# built by pip (pyproject.toml: build.targets), so nothing is compiled twice there.
find_package(Python 3.9 REQUIRED COMPONENTS Interpreter Development.Module)
find_package(nanobind CONFIG REQUIRED)

# The kernels, embedded as for the top-level library (a custom command's output is only buildable
# by targets of its own directory, hence this copy of the rule).
set(_py_gen ${CMAKE_CURRENT_BINARY_DIR}/generated/embedded_sources.cpp)
add_custom_command(
  OUTPUT ${_py_gen}
  COMMAND ${CMAKE_COMMAND} -DOUT=${_py_gen} "-DSOURCES=${_cl_list}" -P ${CMAKE_SOURCE_DIR}/cmake/embed_cl.cmake
  DEPENDS ${DVANET_CL_SOURCES} ${CMAKE_SOURCE_DIR}/cmake/embed_cl.cmake
  COMMENT "Embedding OpenCL kernels (Python module)"
  VERBATIM)

add_library(dvanet_pylib STATIC EXCLUDE_FROM_ALL ${DVANET_LIB_SOURCES} ${_py_gen})
set_target_properties(dvanet_pylib PROPERTIES POSITION_INDEPENDENT_CODE ON)
target_include_directories(dvanet_pylib PUBLIC ${CMAKE_SOURCE_DIR}/include ${CMAKE_SOURCE_DIR}/src)
# No DVANET_SOURCE_DIR / DVANET_INSTALL_DATADIR: the package finds its bundled model itself, inside
# the installed package (dvanet/models/), never in the source tree.
target_compile_definitions(dvanet_pylib
  PUBLIC CL_TARGET_OPENCL_VERSION=120 CL_USE_DEPRECATED_OPENCL_1_2_APIS
  PRIVATE DVANET_VERSION="${PROJECT_VERSION}")
target_compile_options(dvanet_pylib PRIVATE -Wall -Wextra)
target_link_libraries(dvanet_pylib PUBLIC OpenCL::OpenCL clblast ${OpenCV_LIBS})
target_include_directories(dvanet_pylib SYSTEM PUBLIC ${OpenCV_INCLUDE_DIRS})

file(GLOB _py_sources CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/src/*.cpp)
nanobind_add_module(_dvanet NB_STATIC ${_py_sources})
target_link_libraries(_dvanet PRIVATE dvanet_pylib)
target_compile_definitions(_dvanet PRIVATE DVANET_VERSION="${PROJECT_VERSION}")

install(TARGETS _dvanet LIBRARY DESTINATION dvanet COMPONENT python)
install(FILES ${CMAKE_SOURCE_DIR}/models/dvanet_synth.safetensors ${CMAKE_SOURCE_DIR}/models/MODEL_CARD.md
              ${CMAKE_SOURCE_DIR}/models/dvanet_synth.selftest.bin
        DESTINATION dvanet/models COMPONENT python)
