cmake_minimum_required(VERSION 3.22)
project(mocap VERSION 0.1.0 LANGUAGES C CXX)

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
set(CMAKE_POSITION_INDEPENDENT_CODE ON)

if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()

option(MOCAP_ASAN "Build with AddressSanitizer" OFF)
option(MOCAP_UBSAN "Build with UndefinedBehaviorSanitizer" OFF)
option(MOCAP_BUILD_TESTS "Build the tests" ON)
option(MOCAP_BUILD_BENCHMARKS "Build the Google Benchmark programs" ON)
option(MOCAP_WERROR "Treat compiler warnings as errors" OFF)

find_program(MOCAP_CCACHE ccache)
if(MOCAP_CCACHE)
  set(CMAKE_C_COMPILER_LAUNCHER ${MOCAP_CCACHE})
  set(CMAKE_CXX_COMPILER_LAUNCHER ${MOCAP_CCACHE})
endif()

set(CMAKE_RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/bin)
set(CMAKE_LIBRARY_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/lib)
set(CMAKE_ARCHIVE_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/lib)

list(APPEND CMAKE_MODULE_PATH ${CMAKE_CURRENT_SOURCE_DIR}/cmake)
include(Dependencies)
include(MocapHelpers)

if(MOCAP_BUILD_TESTS)
  enable_testing()
endif()

# Layer order: model <- recon <- service <- tools; api <- service, tools.
add_subdirectory(model)
add_subdirectory(recon)
add_subdirectory(api)
add_subdirectory(service)
add_subdirectory(tools)
if(MOCAP_BUILD_TESTS)
  add_subdirectory(tests)
endif()
