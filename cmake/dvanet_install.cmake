# Install rules and the CMake / pkg-config package files (included from the top-level
# CMakeLists.txt after the apps are defined). `cmake --install build --prefix P` gives:
#   P/bin/                    dvanet_cl, dvanet_eval, dvanet_convert, dvanet_tune (RPATH $ORIGIN/../lib)
#   P/lib/                    libdvanet.so.<major> (+ the .so link), or libdvanet.a
#   P/include/dvanet/         the public headers
#   P/lib/cmake/dvanet/       dvanetConfig.cmake, dvanetConfigVersion.cmake, dvanetTargets*.cmake
#   P/lib/pkgconfig/dvanet.pc
#   P/share/dvanet-cl/models/ the bundled model and its card; P/share/dvanet-cl/examples/ the example pair
# Every path inside the package files is relative to P, so the prefix can be moved.
include(CMakePackageConfigHelpers)

install(TARGETS dvanet EXPORT dvanetTargets
  LIBRARY DESTINATION ${CMAKE_INSTALL_LIBDIR} NAMELINK_COMPONENT Runtime
  ARCHIVE DESTINATION ${CMAKE_INSTALL_LIBDIR}
  RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
install(DIRECTORY ${CMAKE_SOURCE_DIR}/include/dvanet DESTINATION ${CMAKE_INSTALL_INCLUDEDIR}
  FILES_MATCHING PATTERN "*.hpp")

set(DVANET_CMAKE_DIR ${CMAKE_INSTALL_LIBDIR}/cmake/dvanet)
install(EXPORT dvanetTargets NAMESPACE dvanet:: DESTINATION ${DVANET_CMAKE_DIR})
# A static libdvanet.a needs its private dependencies at the consumer's link: the config file then
# finds them (find_dependency); the shared library needs nothing.
if(BUILD_SHARED_LIBS)
  set(DVANET_CONFIG_DEPENDENCIES "")
  set(DVANET_PC_LIBS_PRIVATE "")
else()
  set(DVANET_CONFIG_DEPENDENCIES "find_dependency(OpenCL)\nfind_dependency(CLBlast)\nfind_dependency(OpenCV COMPONENTS core imgproc calib3d)")
  set(DVANET_PC_LIBS_PRIVATE "-lclblast -lOpenCL -lopencv_calib3d -lopencv_imgproc -lopencv_core -lstdc++ -lm -lpthread")
endif()
configure_package_config_file(${CMAKE_SOURCE_DIR}/cmake/dvanetConfig.cmake.in
  ${CMAKE_BINARY_DIR}/package/dvanetConfig.cmake INSTALL_DESTINATION ${DVANET_CMAKE_DIR})
# The major version is the ABI (SONAME) version: any 2.x.y satisfies find_package(dvanet 2.0); a
# public-API break bumps the major and the SONAME (docs/architecture.md).
write_basic_package_version_file(${CMAKE_BINARY_DIR}/package/dvanetConfigVersion.cmake
  VERSION ${PROJECT_VERSION} COMPATIBILITY SameMajorVersion)
install(FILES ${CMAKE_BINARY_DIR}/package/dvanetConfig.cmake ${CMAKE_BINARY_DIR}/package/dvanetConfigVersion.cmake
  DESTINATION ${DVANET_CMAKE_DIR})
# dvanet.pc names its prefix relative to its own folder (${pcfiledir}), so a moved prefix keeps working.
file(RELATIVE_PATH DVANET_PC_UP /p/${CMAKE_INSTALL_LIBDIR}/pkgconfig /p)
configure_file(${CMAKE_SOURCE_DIR}/cmake/dvanet.pc.in ${CMAKE_BINARY_DIR}/package/dvanet.pc @ONLY)
install(FILES ${CMAKE_BINARY_DIR}/package/dvanet.pc DESTINATION ${CMAKE_INSTALL_LIBDIR}/pkgconfig)

install(TARGETS ${DVANET_INSTALLED_APPS} RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
install(FILES ${CMAKE_SOURCE_DIR}/models/dvanet_synth.safetensors ${CMAKE_SOURCE_DIR}/models/MODEL_CARD.md
              ${CMAKE_SOURCE_DIR}/models/dvanet_synth_failures.png ${CMAKE_SOURCE_DIR}/models/dvanet_synth.selftest.bin
        DESTINATION ${CMAKE_INSTALL_DATADIR}/dvanet-cl/models)
install(FILES ${CMAKE_SOURCE_DIR}/examples/motorcycle_pair.png DESTINATION ${CMAKE_INSTALL_DATADIR}/dvanet-cl/examples)
install(DIRECTORY ${CMAKE_SOURCE_DIR}/examples/consumer DESTINATION ${CMAKE_INSTALL_DATADIR}/dvanet-cl/examples)
