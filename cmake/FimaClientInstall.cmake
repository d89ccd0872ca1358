# What the client packages hold (docs/protocol.md §8, tests/packaging): included by
# FimaPackaging.cmake. Three components beside the reader's own (`reader`):
#   client_lib     libfima-client2     /usr/lib/<multiarch>/libfima-client.so.2 (client/CMakeLists.txt)
#   client_dev     libfima-client-dev  the headers under /usr/include/fima, the .so link, the CMake
#                                      package FimaClient (target FimaClient::fima_client), fima-client.pc
#   python_client  python3-fima-client the module fima_client (client/python), the standard library only
include(CMakePackageConfigHelpers)

# Debian's multiarch folder (bookworm: x86_64-linux-gnu, aarch64-linux-gnu), as dh does.
if(CMAKE_LIBRARY_ARCHITECTURE)
  set(FIMA_LIBDIR lib/${CMAKE_LIBRARY_ARCHITECTURE})
else()
  set(FIMA_LIBDIR lib)
endif()
set(FIMA_CLIENT_CMAKE_DIR ${FIMA_LIBDIR}/cmake/FimaClient)
get_target_property(FIMA_CLIENT_SOVERSION fima_client SOVERSION)
get_target_property(FIMA_CLIENT_PUBLIC_HEADERS fima_client FIMA_PUBLIC_HEADERS)

install(TARGETS fima_client EXPORT FimaClientTargets
        LIBRARY DESTINATION ${FIMA_LIBDIR} COMPONENT client_lib NAMELINK_COMPONENT client_dev)
fima_install_strip_notes(${FIMA_LIBDIR}/$<TARGET_FILE_NAME:fima_client> COMPONENT client_lib)
# The headers keep their paths in the source tree: `#include "client/stream_client.hpp"` as in
# the reader's own code (the include directory is /usr/include/fima).
foreach(h ${FIMA_CLIENT_PUBLIC_HEADERS})
  get_filename_component(dir ${h} DIRECTORY)
  install(FILES ${PROJECT_SOURCE_DIR}/${h} DESTINATION include/fima/${dir} COMPONENT client_dev)
endforeach()
install(FILES ${PROJECT_SOURCE_DIR}/core/common/expected.hpp DESTINATION include/fima/core/common
        COMPONENT client_dev)
install(EXPORT FimaClientTargets NAMESPACE FimaClient:: DESTINATION ${FIMA_CLIENT_CMAKE_DIR}
        COMPONENT client_dev)
configure_file(${PROJECT_SOURCE_DIR}/packaging/client/FimaClientConfig.cmake.in
               ${PROJECT_BINARY_DIR}/packaging/FimaClientConfig.cmake @ONLY)
write_basic_package_version_file(${PROJECT_BINARY_DIR}/packaging/FimaClientConfigVersion.cmake
                                 VERSION ${PROJECT_VERSION} COMPATIBILITY SameMinorVersion)
install(FILES ${PROJECT_BINARY_DIR}/packaging/FimaClientConfig.cmake
              ${PROJECT_BINARY_DIR}/packaging/FimaClientConfigVersion.cmake
        DESTINATION ${FIMA_CLIENT_CMAKE_DIR} COMPONENT client_dev)
configure_file(${PROJECT_SOURCE_DIR}/packaging/client/fima-client.pc.in
               ${PROJECT_BINARY_DIR}/packaging/fima-client.pc @ONLY)
install(FILES ${PROJECT_BINARY_DIR}/packaging/fima-client.pc DESTINATION ${FIMA_LIBDIR}/pkgconfig
        COMPONENT client_dev)

install(FILES ${PROJECT_SOURCE_DIR}/client/python/fima_client/__init__.py
        DESTINATION lib/python3/dist-packages/fima_client COMPONENT python_client)

# Each package's /usr/share/doc/<package>: the copyright and the source's changelog (Debian wants
# both in every binary package), and the protocol for the two client packages.
foreach(pair client_lib:libfima-client2 client_dev:libfima-client-dev python_client:python3-fima-client)
  string(REPLACE ":" ";" pair ${pair})
  list(GET pair 0 component)
  list(GET pair 1 package)
  install(FILES ${FIMA_PKG_SRC}/debian/copyright ${FIMA_PKG_BIN}/changelog.gz
          DESTINATION share/doc/${package} COMPONENT ${component})
  if(NOT component STREQUAL client_lib)
    install(FILES ${PROJECT_SOURCE_DIR}/docs/protocol.md DESTINATION share/doc/${package} COMPONENT ${component})
  endif()
endforeach()
