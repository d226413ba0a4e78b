# A program that uses the installed dvanet-cl library and nothing else of the project:
#   cmake -S examples/consumer -B build-consumer -DCMAKE_PREFIX_PATH=/path/to/prefix
#   cmake --build build-consumer
#   build-consumer/dvanet_consumer WEIGHTS LEFT.ppm RIGHT.ppm OUT.f32 [MAXDISP] [DEVICE]
# It needs no OpenCL, CLBlast, OpenCV or Eigen development package: the public headers use none.
cmake_minimum_required(VERSION 3.16)
project(dvanet_consumer LANGUAGES CXX)
set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)

find_package(dvanet 2.0 REQUIRED)

add_executable(dvanet_consumer main.cpp)
target_link_libraries(dvanet_consumer PRIVATE dvanet::dvanet)
