# The Debian package (included last from the top-level CMakeLists.txt): from the build folder,
#   cpack -G DEB        ->  dvanet-cl_<version>_<arch>.deb
# installs under /usr what `cmake --install` installs. Depends is computed by dpkg-shlibdeps from
# the ELF files (CLBlast, OpenCV, the OpenCL ICD loader, libstdc++ ...); an OpenCL driver is
# recommended, not required (any vendor's ICD will do). The package has a shlibs file, and the
# only maintainer scripts are the postinst / postrm CPack writes for a library in /usr/lib: they run
# ldconfig (tools/package/check_deb.sh checks that they do nothing else).
set(CPACK_PACKAGE_NAME dvanet-cl)
set(CPACK_PACKAGE_VERSION ${PROJECT_VERSION})
set(CPACK_PACKAGE_VENDOR "dvanet-cl")
set(CPACK_PACKAGE_CONTACT "dvanet-cl maintainers <dvanet-cl@localhost>")
set(CPACK_PACKAGE_DESCRIPTION_SUMMARY "DVANet stereo matching on any OpenCL device (CLI, C++ library, evaluation)")
set(CPACK_PACKAGE_DESCRIPTION "dvanet_cl computes disparity and depth from a stereo pair with the DVANet network on any OpenCL device; the package holds the tools, libdvanet.so.${PROJECT_VERSION_MAJOR} with its headers and CMake/pkg-config files, the bundled model and an example pair.")
set(CPACK_PACKAGING_INSTALL_PREFIX /usr)
set(CPACK_DEBIAN_FILE_NAME DEB-DEFAULT)   # dvanet-cl_<version>_<arch>.deb
set(CPACK_DEBIAN_PACKAGE_SECTION science)
set(CPACK_DEBIAN_PACKAGE_SHLIBDEPS ON)
set(CPACK_DEBIAN_PACKAGE_GENERATE_SHLIBS ON)
set(CPACK_DEBIAN_PACKAGE_GENERATE_SHLIBS_POLICY "=")
# dpkg-shlibdeps must find libdvanet.so.2 of this very package when it reads the tools.
set(CPACK_DEBIAN_PACKAGE_SHLIBDEPS_PRIVATE_DIRS ${CMAKE_BINARY_DIR})
set(CPACK_DEBIAN_PACKAGE_RECOMMENDS "pocl-opencl-icd | opencl-icd")
set(CPACK_GENERATOR DEB)
include(CPack)
