# The libraries (included from the top-level CMakeLists.txt after the find_package calls and the
# kernel-embedding rule). One compilation, three libraries:
#
#   dvanet_core     OBJECT: the engine (src/{model,runtime,ops,weights}, src/eval/metrics.cpp, the
#                   embedded kernels), compiled once, position-independent, hidden visibility.
#   dvanet          the PUBLIC library, for consumers: libdvanet.so.<major> (SONAME, only the
#                   DVANET_API symbols of namespace dvanet exported: cmake/dvanet.map), or libdvanet.a
#                   with -DBUILD_SHARED_LIBS=OFF. Installed and exported as dvanet::dvanet. Its
#                   usage requirements are include/ only: OpenCL, CLBlast and OpenCV (core, imgproc,
#                   calib3d: resampling and rectification) stay private.
#   dvanet_internal STATIC: the engine's objects plus the tools' code (src/io, src/eval), for the
#                   tests, the benchmarks and dvanet_tune, which use the
#                   internal namespaces (rt::, ops::, net::, io::). Never installed.
#
# The installed tools dvanet_cl, dvanet_eval and dvanet_convert link `dvanet` (one copy of the
# engine in the package) plus the objects of dvanet_tools (src/io, src/eval minus metrics.cpp: file
# formats and evaluation, compiled into each tool). dvanet_tune drives rt::Context and the op
# launchers directly, which the public library does not export, so it links dvanet_internal
# (docs/architecture.md, "Packaging and ABI").
option(BUILD_SHARED_LIBS "Build libdvanet as a shared library (OFF: static libdvanet.a)" ON)

file(GLOB_RECURSE DVANET_CORE_SOURCES CONFIGURE_DEPENDS
  ${CMAKE_SOURCE_DIR}/src/model/*.cpp ${CMAKE_SOURCE_DIR}/src/runtime/*.cpp
  ${CMAKE_SOURCE_DIR}/src/ops/*.cpp ${CMAKE_SOURCE_DIR}/src/weights/*.cpp)
# src/io/rectify.cpp implements the public include/dvanet/rectify.hpp (with its calibration-file reader).
list(APPEND DVANET_CORE_SOURCES ${CMAKE_SOURCE_DIR}/src/eval/metrics.cpp ${CMAKE_SOURCE_DIR}/src/io/rectify.cpp
     ${CMAKE_SOURCE_DIR}/src/io/filestorage.cpp ${DVANET_GEN_DIR}/embedded_sources.cpp)
file(GLOB_RECURSE DVANET_TOOLS_SOURCES CONFIGURE_DEPENDS ${CMAKE_SOURCE_DIR}/src/io/*.cpp ${CMAKE_SOURCE_DIR}/src/eval/*.cpp)
list(REMOVE_ITEM DVANET_TOOLS_SOURCES ${CMAKE_SOURCE_DIR}/src/eval/metrics.cpp ${CMAKE_SOURCE_DIR}/src/io/rectify.cpp
     ${CMAKE_SOURCE_DIR}/src/io/filestorage.cpp)

set(_dvanet_cl_defs CL_TARGET_OPENCL_VERSION=120 CL_USE_DEPRECATED_OPENCL_1_2_APIS)

add_library(dvanet_core OBJECT ${DVANET_CORE_SOURCES})
set_target_properties(dvanet_core PROPERTIES POSITION_INDEPENDENT_CODE ON
  CXX_VISIBILITY_PRESET hidden VISIBILITY_INLINES_HIDDEN ON)
target_include_directories(dvanet_core PUBLIC ${CMAKE_SOURCE_DIR}/include PRIVATE ${CMAKE_SOURCE_DIR}/src)
target_compile_definitions(dvanet_core PUBLIC ${_dvanet_cl_defs} PRIVATE DVANET_VERSION="${PROJECT_VERSION}")
target_compile_options(dvanet_core PRIVATE -Wall -Wextra)
# OpenCV's core/imgproc/calib3d: the resampling of ModelOptions::scale and the rectification of
# dvanet::Rectifier (private to the library: no OpenCV type or header in include/dvanet/).
set(DVANET_CORE_OPENCV opencv_core opencv_imgproc opencv_calib3d)
target_include_directories(dvanet_core SYSTEM PRIVATE ${OpenCV_INCLUDE_DIRS})
target_link_libraries(dvanet_core PUBLIC OpenCL::OpenCL clblast ${DVANET_CORE_OPENCV})

add_library(dvanet_tools OBJECT ${DVANET_TOOLS_SOURCES})
set_target_properties(dvanet_tools PROPERTIES POSITION_INDEPENDENT_CODE ON)
target_include_directories(dvanet_tools PUBLIC ${CMAKE_SOURCE_DIR}/include ${CMAKE_SOURCE_DIR}/src)
target_include_directories(dvanet_tools SYSTEM PUBLIC ${OpenCV_INCLUDE_DIRS})
target_compile_definitions(dvanet_tools PRIVATE
  DVANET_INSTALL_DATADIR="${CMAKE_INSTALL_PREFIX}/${CMAKE_INSTALL_DATADIR}/dvanet-cl"
  DVANET_SOURCE_DIR="${CMAKE_SOURCE_DIR}")
target_compile_options(dvanet_tools PRIVATE -Wall -Wextra)

# The public library.
add_library(dvanet $<TARGET_OBJECTS:dvanet_core>)
add_library(dvanet::dvanet ALIAS dvanet)
target_include_directories(dvanet PUBLIC
  $<BUILD_INTERFACE:${CMAKE_SOURCE_DIR}/include> $<INSTALL_INTERFACE:${CMAKE_INSTALL_INCLUDEDIR}>)
target_link_libraries(dvanet PRIVATE OpenCL::OpenCL clblast ${DVANET_CORE_OPENCV})
set_target_properties(dvanet PROPERTIES VERSION ${PROJECT_VERSION} SOVERSION ${PROJECT_VERSION_MAJOR}
  EXPORT_NAME dvanet)
if(BUILD_SHARED_LIBS)
  target_link_options(dvanet PRIVATE "LINKER:--version-script=${CMAKE_SOURCE_DIR}/cmake/dvanet.map"
                      "LINKER:--no-undefined")
  set_property(TARGET dvanet APPEND PROPERTY LINK_DEPENDS ${CMAKE_SOURCE_DIR}/cmake/dvanet.map)
endif()

# The internal library of the tests, benchmarks and dvanet_tune.
add_library(dvanet_internal STATIC $<TARGET_OBJECTS:dvanet_core> $<TARGET_OBJECTS:dvanet_tools>)
target_include_directories(dvanet_internal PUBLIC ${CMAKE_SOURCE_DIR}/include ${CMAKE_SOURCE_DIR}/src)
target_include_directories(dvanet_internal SYSTEM PUBLIC ${OpenCV_INCLUDE_DIRS})
target_compile_definitions(dvanet_internal PUBLIC ${_dvanet_cl_defs})
target_link_libraries(dvanet_internal PUBLIC OpenCL::OpenCL clblast ${OpenCV_LIBS})

# The executables of apps/: every apps/<name>.cpp is one, with the sources of apps/<name>/ if any.
# `internal` = link dvanet_internal (internal namespaces), else the public library + the tools' code.
function(dvanet_add_app app src internal)
  file(GLOB app_parts CONFIGURE_DEPENDS ${CMAKE_SOURCE_DIR}/apps/${app}/*.cpp)
  if(internal)
    add_executable(${app} ${src} ${app_parts})
    target_link_libraries(${app} PRIVATE dvanet_internal)
  else()
    add_executable(${app} ${src} ${app_parts} $<TARGET_OBJECTS:dvanet_tools>)
    target_link_libraries(${app} PRIVATE dvanet ${OpenCV_LIBS})
    target_include_directories(${app} SYSTEM PRIVATE ${OpenCV_INCLUDE_DIRS})
  endif()
  target_include_directories(${app} PRIVATE ${CMAKE_SOURCE_DIR}/include ${CMAKE_SOURCE_DIR}/src ${CMAKE_SOURCE_DIR}/apps)
  target_compile_definitions(${app} PRIVATE DVANET_VERSION="${PROJECT_VERSION}")
  # Installed tools find libdvanet.so relative to themselves (a moved prefix keeps working).
  set_target_properties(${app} PROPERTIES INSTALL_RPATH "$ORIGIN/../${CMAKE_INSTALL_LIBDIR}")
endfunction()
