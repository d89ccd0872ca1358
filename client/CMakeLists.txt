# fima::stream_client: the binary stream's client library for AMR controllers (docs/protocol.md
# §8), its own floor above protocol/ (protocol/ stays pure: no sockets, no threads). Boost.Asio
# stays inside its .cpp.
add_library(fima_stream_client stream_client.cpp)
add_library(fima::stream_client ALIAS fima_stream_client)
find_package(Threads REQUIRED)
target_link_libraries(fima_stream_client PUBLIC fima::protocol PRIVATE fima_compile_options Boost::headers Threads::Threads)

# The same client as a shared library for integrators: libfima-client.so.2 in the Debian packages
# libfima-client2 (the library) and libfima-client-dev (headers, CMake config, pkg-config), built
# from the same sources with position-independent code. Only fima:: symbols are exported
# (fima_client.map): Boost.Asio, zlib's use and the standard library's instantiations stay inside.
# SOVERSION is the ABI: bump it (and VERSION) with any change of a public struct's layout or a
# function's signature (the headers' structs are the wire's fields, so a new field is a new ABI).
# FIMA_PUBLIC_HEADERS: the headers libfima-client-dev installs, by their paths in the source tree,
# which are their paths under /usr/include/fima (cmake/FimaClientInstall.cmake).
add_library(fima_client SHARED stream_client.cpp ${PROJECT_SOURCE_DIR}/protocol/stream_frame.cpp
                               ${PROJECT_SOURCE_DIR}/protocol/stream_messages.cpp)
add_library(FimaClient::fima_client ALIAS fima_client)
set_target_properties(fima_client PROPERTIES
  OUTPUT_NAME fima-client
  VERSION 2.0.0
  SOVERSION 2
  FIMA_PUBLIC_HEADERS
    "client/stream_client.hpp;protocol/stream_messages.hpp;protocol/stream_frame.hpp;protocol/reader_result.hpp"
  CXX_VISIBILITY_PRESET default
  EXPORT_NAME fima_client)
target_include_directories(fima_client PUBLIC $<BUILD_INTERFACE:${PROJECT_SOURCE_DIR}>
                                              $<INSTALL_INTERFACE:include/fima>)
target_compile_features(fima_client PUBLIC cxx_std_20)
target_link_libraries(fima_client PRIVATE $<BUILD_INTERFACE:fima_compile_options> Boost::headers
                                          Threads::Threads ZLIB::ZLIB)
target_link_options(fima_client PRIVATE LINKER:--version-script=${CMAKE_CURRENT_SOURCE_DIR}/fima_client.map
                                        LINKER:-z,relro,-z,now)
if(FIMA_SANITIZE OR FIMA_TSAN)
  # Not built by default there: no package is made of an instrumented build, and a sanitizer's
  # runtime lives in the program, so the library's references to it stay undefined.
  set_target_properties(fima_client PROPERTIES EXCLUDE_FROM_ALL ON)
else()
  target_link_options(fima_client PRIVATE LINKER:--no-undefined) # every dependency named
endif()
set_property(TARGET fima_client APPEND PROPERTY LINK_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/fima_client.map)
