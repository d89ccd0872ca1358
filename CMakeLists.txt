cmake_minimum_required(VERSION 3.25)
project(fima-reader VERSION 0.1.0 LANGUAGES C CXX
        DESCRIPTION "Fiducial marker reader appliance for AMR docking")

set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
# install() rules without a COMPONENT are the reader's package (cmake/FimaPackaging.cmake).
set(CMAKE_INSTALL_DEFAULT_COMPONENT_NAME reader)
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE RelWithDebInfo CACHE STRING "Build type" FORCE)
endif()

option(FIMA_WERROR "Treat compiler warnings as errors" ON)
option(FIMA_SANITIZE "Build with AddressSanitizer and UndefinedBehaviorSanitizer" OFF)
option(FIMA_TSAN "Build with ThreadSanitizer" OFF)
option(FIMA_BUILD_TESTS "Build the GoogleTest suites" ON)
option(FIMA_BUILD_BENCH "Define the benchmarks of bench/ (built by the target fima_benchmarks: make bench)" ON)
option(FIMA_BUILD_FUZZ "Build the libFuzzer targets in tests/fuzz/ (clang only)" OFF)
# Unity builds (each target's .cpp files compiled in batches of 8, CMake's default): the sanitizer
# builds use it (make san-build, make tsan-build; docs/ci.md), where it cuts the compilation's CPU
# time by more than a quarter. The normal build stays one .cpp per compile command: clang-tidy
# reads them.
option(FIMA_UNITY_BUILD "Compile every target as a unity build (CMAKE_UNITY_BUILD)" OFF)
if(FIMA_UNITY_BUILD)
  set(CMAKE_UNITY_BUILD ON)
endif()

if(FIMA_SANITIZE AND FIMA_TSAN)
  message(FATAL_ERROR "FIMA_SANITIZE and FIMA_TSAN cannot be combined")
endif()

include(cmake/FimaCompileOptions.cmake)
include(cmake/FimaDependencies.cmake)
include(cmake/FimaInstallStrip.cmake)

add_subdirectory(core)
add_subdirectory(eval)
add_subdirectory(protocol)
add_subdirectory(client)
add_subdirectory(server)
add_subdirectory(web)
add_subdirectory(app)
include(cmake/FimaPackaging.cmake) # the Debian package: make package

if(FIMA_BUILD_TESTS)
  enable_testing()
  add_subdirectory(tests)
endif()
if(FIMA_BUILD_BENCH)
  # Not part of the default build, which `make test` and CI build: `make bench` builds them. Their
  # compile commands stay in compile_commands.json for clang-tidy and editors.
  add_subdirectory(bench EXCLUDE_FROM_ALL)
endif()
if(FIMA_BUILD_FUZZ)
  add_subdirectory(tests/fuzz)
else()
  # Not built: the fuzz targets' compile commands, for clang-tidy (tests/fuzz/CMakeLists.txt).
  add_subdirectory(tests/fuzz EXCLUDE_FROM_ALL)
endif()

# Generated sources stay out of the unity batches: protoc's .pb.cc files are not written to share
# a translation unit with anything (their file-local names, the warnings they are compiled without).
# Set here, over every target, so that server/fleet/CMakeLists.txt need not know of unity builds.
function(fima_skip_unity_generated dir)
  get_property(targets DIRECTORY ${dir} PROPERTY BUILDSYSTEM_TARGETS)
  foreach(t ${targets})
    get_target_property(sources ${t} SOURCES)
    foreach(s ${sources})
      if(s MATCHES "\\.pb\\.cc$")
        set_source_files_properties(${s} TARGET_DIRECTORY ${t}
                                    PROPERTIES SKIP_UNITY_BUILD_INCLUSION ON)
      endif()
    endforeach()
  endforeach()
  get_property(subdirs DIRECTORY ${dir} PROPERTY SUBDIRECTORIES)
  foreach(d ${subdirs})
    fima_skip_unity_generated(${d})
  endforeach()
endfunction()
if(FIMA_UNITY_BUILD)
  fima_skip_unity_generated(${PROJECT_SOURCE_DIR})
endif()
