# libFuzzer targets for the parsers of untrusted files (not part of the default build).
#   cmake -S . -B build-fuzz -DCMAKE_C_COMPILER=clang -DCMAKE_CXX_COMPILER=clang++ \
#         -DDVANET_FUZZ=ON -DDVANET_BUILD_TESTS=OFF
#   cmake --build build-fuzz --target fuzz_targets -j2
# or simply fuzz/run_fuzz.sh TARGET SECONDS (configures, builds and runs one target).
#
# The parsers' sources are compiled again here, instrumented (-fsanitize=fuzzer-no-link plus
# ASan + UBSan); nothing of the OpenCL side is linked.
if(NOT CMAKE_CXX_COMPILER_ID MATCHES "Clang")
  message(FATAL_ERROR "DVANET_FUZZ needs clang (libFuzzer): configure with -DCMAKE_CXX_COMPILER=clang++")
endif()

set(DVANET_FUZZ_SAN -fsanitize=address,undefined -fno-sanitize-recover=undefined -fno-omit-frame-pointer)
set(DVANET_FUZZ_PARSERS
  ${CMAKE_SOURCE_DIR}/src/weights/checkpoint.cpp
  ${CMAKE_SOURCE_DIR}/src/weights/pickle_reader.cpp
  ${CMAKE_SOURCE_DIR}/src/weights/safetensors.cpp
  ${CMAKE_SOURCE_DIR}/src/weights/weights.cpp
  ${CMAKE_SOURCE_DIR}/src/weights/zip_reader.cpp
  ${CMAKE_SOURCE_DIR}/src/io/image.cpp
  ${CMAKE_SOURCE_DIR}/src/io/pfm.cpp
  ${CMAKE_SOURCE_DIR}/src/io/calib.cpp
  ${CMAKE_SOURCE_DIR}/src/io/rectify.cpp
  ${CMAKE_SOURCE_DIR}/src/io/filestorage.cpp
  ${CMAKE_SOURCE_DIR}/src/io/outputs.cpp)
add_library(dvanet_fuzz_parsers STATIC ${DVANET_FUZZ_PARSERS})
target_include_directories(dvanet_fuzz_parsers PUBLIC ${CMAKE_SOURCE_DIR}/include ${CMAKE_SOURCE_DIR}/src)
target_include_directories(dvanet_fuzz_parsers SYSTEM PUBLIC ${OpenCV_INCLUDE_DIRS})
target_compile_definitions(dvanet_fuzz_parsers PRIVATE DVANET_VERSION="${PROJECT_VERSION}"
  DVANET_INSTALL_DATADIR="${CMAKE_INSTALL_PREFIX}/share/dvanet-cl" DVANET_SOURCE_DIR="${CMAKE_SOURCE_DIR}")
target_compile_options(dvanet_fuzz_parsers PUBLIC -g -O1 ${DVANET_FUZZ_SAN} PRIVATE -fsanitize=fuzzer-no-link)
target_link_options(dvanet_fuzz_parsers PUBLIC ${DVANET_FUZZ_SAN})
target_link_libraries(dvanet_fuzz_parsers PUBLIC ${OpenCV_LIBS})

add_custom_target(fuzz_targets)
file(GLOB DVANET_FUZZ_TARGETS CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/fuzz_*.cpp)
foreach(f_src IN LISTS DVANET_FUZZ_TARGETS)
  get_filename_component(f ${f_src} NAME_WE)
  add_executable(${f} ${f_src})
  target_compile_options(${f} PRIVATE -fsanitize=fuzzer)
  target_link_options(${f} PRIVATE -fsanitize=fuzzer)
  target_link_libraries(${f} PRIVATE dvanet_fuzz_parsers)
  add_dependencies(fuzz_targets ${f})
endforeach()
