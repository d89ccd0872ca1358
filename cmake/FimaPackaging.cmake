# The Debian packages (docs/deploy.md): `make package` runs cpack with this setup and writes four
# into build/packages, one per install component:
#   fima-reader_<version>_<arch>.deb          (component reader) the appliance
#   libfima-client2_<version>_<arch>.deb      (client_lib) the stream client's shared library
#   libfima-client-dev_<version>_<arch>.deb   (client_dev) its headers, CMake package, pkg-config
#   python3-fima-client_<version>_all.deb     (python_client) the Python client
# fima-reader holds what the rules below install (with CPACK_PACKAGING_INSTALL_PREFIX /usr): the
# program, its man page (help2man, from the program's own help at build time), the systemd unit,
# the udev rule, the sysusers.d file, the default options (the one conffile), the documents, the
# copyright and changelog; the client packages what cmake/FimaClientInstall.cmake installs.
# The tests in tests/packaging build them and check them (ctest -L packaging).
find_program(FIMA_HELP2MAN help2man)
if(NOT FIMA_HELP2MAN)
  message(FATAL_ERROR "help2man is missing (the man page is made from `fima --help`): run packaging/install-deps.sh")
endif()

set(FIMA_PKG_SRC ${PROJECT_SOURCE_DIR}/packaging)
set(FIMA_PKG_BIN ${PROJECT_BINARY_DIR}/packaging)

# The changelog's newest entry must be this version: a release bumps both (lintian checks it too).
file(STRINGS ${FIMA_PKG_SRC}/debian/changelog FIMA_CHANGELOG_TOP LIMIT_COUNT 1)
if(NOT FIMA_CHANGELOG_TOP MATCHES "^fima-reader \\(([^)]+)\\) ")
  message(FATAL_ERROR "packaging/debian/changelog: the first line is not a Debian changelog entry")
endif()
if(NOT CMAKE_MATCH_1 STREQUAL PROJECT_VERSION)
  message(FATAL_ERROR "packaging/debian/changelog's newest entry is ${CMAKE_MATCH_1}, the project is "
                      "${PROJECT_VERSION}: add an entry for ${PROJECT_VERSION}")
endif()

# The changelog's date: the man page's (reproducible builds).
execute_process(COMMAND dpkg-parsechangelog -l ${FIMA_PKG_SRC}/debian/changelog -STimestamp
                OUTPUT_VARIABLE FIMA_CHANGELOG_EPOCH OUTPUT_STRIP_TRAILING_WHITESPACE RESULT_VARIABLE _rc)
if(NOT _rc EQUAL 0 OR NOT FIMA_CHANGELOG_EPOCH MATCHES "^[0-9]+$")
  message(FATAL_ERROR "packaging/debian/changelog: dpkg-parsechangelog cannot read its date (dpkg-dev installed?)")
endif()

# fima(1). A cross build runs the program under CMAKE_CROSSCOMPILING_EMULATOR (qemu-user).
set(FIMA_MAN_EMULATOR "")
if(CMAKE_CROSSCOMPILING_EMULATOR)
  list(JOIN CMAKE_CROSSCOMPILING_EMULATOR " " FIMA_MAN_EMULATOR)
endif()
add_custom_command(
  OUTPUT ${FIMA_PKG_BIN}/fima.1.gz
  COMMAND ${CMAKE_COMMAND} -DFIMA=$<TARGET_FILE:fima> -DEMULATOR=${FIMA_MAN_EMULATOR} -DHELP2MAN=${FIMA_HELP2MAN}
          -DDATE_EPOCH=${FIMA_CHANGELOG_EPOCH}
          -DINCLUDE=${FIMA_PKG_SRC}/debian/fima.h2m -DWORK_DIR=${FIMA_PKG_BIN}/man -DOUTPUT=${FIMA_PKG_BIN}/fima.1.gz
          -P ${PROJECT_SOURCE_DIR}/cmake/FimaManPage.cmake
  DEPENDS fima ${FIMA_PKG_SRC}/debian/fima.h2m ${FIMA_PKG_SRC}/debian/changelog
          ${PROJECT_SOURCE_DIR}/cmake/FimaManPage.cmake
  COMMENT "fima(1) from fima --help (help2man)")
# The changelog, gzipped without a time stamp, as Debian wants it.
add_custom_command(
  OUTPUT ${FIMA_PKG_BIN}/changelog.gz
  COMMAND gzip -9n -c ${FIMA_PKG_SRC}/debian/changelog > ${FIMA_PKG_BIN}/changelog.gz
  DEPENDS ${FIMA_PKG_SRC}/debian/changelog
  COMMENT "changelog.gz")
add_custom_target(fima_package_files ALL DEPENDS ${FIMA_PKG_BIN}/fima.1.gz ${FIMA_PKG_BIN}/changelog.gz)

# What the package holds besides /usr/bin/fima (app/CMakeLists.txt). Absolute paths where Debian 12
# wants them outside /usr (units and udev rules still live in /lib on bookworm).
set(FIMA_DOC_DIR share/doc/fima-reader)
install(FILES ${FIMA_PKG_BIN}/fima.1.gz DESTINATION share/man/man1)
install(FILES ${FIMA_PKG_SRC}/systemd/fima-reader.service DESTINATION /lib/systemd/system)
install(FILES ${FIMA_PKG_SRC}/udev/60-fima-reader.rules DESTINATION /lib/udev/rules.d)
install(FILES ${FIMA_PKG_SRC}/debian/fima-reader.sysusers DESTINATION lib/sysusers.d RENAME fima-reader.conf)
install(FILES ${FIMA_PKG_SRC}/debian/fima-reader.default DESTINATION /etc/default RENAME fima-reader)
install(FILES ${FIMA_PKG_SRC}/debian/copyright ${FIMA_PKG_BIN}/changelog.gz DESTINATION ${FIMA_DOC_DIR})
install(FILES ${PROJECT_SOURCE_DIR}/docs/deploy.md ${PROJECT_SOURCE_DIR}/docs/modbus.md
              ${PROJECT_SOURCE_DIR}/docs/protocol.md ${PROJECT_SOURCE_DIR}/docs/server.md
              ${PROJECT_SOURCE_DIR}/docs/store.md ${PROJECT_SOURCE_DIR}/docs/http-api.md
              ${PROJECT_SOURCE_DIR}/docs/camera-and-light.md ${PROJECT_SOURCE_DIR}/docs/calibration.md
        DESTINATION ${FIMA_DOC_DIR})

include(${PROJECT_SOURCE_DIR}/cmake/FimaClientInstall.cmake)

# fima_deb_description(<COMPONENT> "summary\n" "line\n" ...): that package's Description, its
# summary first (Debian's form: cpack indents the lines after it).
function(fima_deb_description component)
  list(JOIN ARGN "" text)
  set(CPACK_DEBIAN_${component}_DESCRIPTION "${text}" PARENT_SCOPE)
endfunction()

set(CPACK_GENERATOR DEB)
set(CPACK_DEB_COMPONENT_INSTALL ON)
set(CPACK_COMPONENTS_ALL reader client_lib client_dev python_client)
set(CPACK_PACKAGE_NAME fima-reader)
set(CPACK_PACKAGE_VERSION ${PROJECT_VERSION})
set(CPACK_PACKAGING_INSTALL_PREFIX /usr)
set(CPACK_PACKAGE_DIRECTORY ${PROJECT_BINARY_DIR}/packages)
set(CPACK_PACKAGE_CONTACT "FiMa-Reader maintainers <maintainers@users.noreply.fimareader.example>")
# Empty: each package's description below starts with its own summary line (CPack would put
# one shared summary before every component's description).
set(CPACK_PACKAGE_DESCRIPTION_SUMMARY "")
set(CPACK_DEBIAN_READER_PACKAGE_NAME fima-reader)
fima_deb_description(READER
    "fiducial marker reader appliance for AMR docking\n"
    "FiMa-Reader reads DAH patterns (Data Matrix and AprilTag hybrids) from a camera\n"
    "and reports each station's payload, pose and docking offset to PLCs over\n"
    "Modbus TCP and to AMR controllers over a binary TCP stream, with a web UI\n"
    "for setup and an SQLite store. The package runs it as the hardened systemd\n"
    "service fima-reader, with a watchdog.")
set(CPACK_DEBIAN_FILE_NAME DEB-DEFAULT) # <package>_<version>_<arch>.deb
set(CPACK_DEBIAN_PACKAGE_SECTION misc)
set(CPACK_DEBIAN_PACKAGE_PRIORITY optional)
set(CPACK_DEBIAN_PACKAGE_SHLIBDEPS ON) # the libraries' packages, by dpkg-shlibdeps
set(CPACK_STRIP_FILES ON)
set(CPACK_DEBIAN_PACKAGE_CONTROL_STRICT_PERMISSION ON)
set(CPACK_DEBIAN_PACKAGE_SOURCE fima-reader) # one source, four binary packages

# fima-reader. systemd: the unit and systemd-sysusers (postinst); passwd: userdel (postrm purge).
set(CPACK_DEBIAN_READER_PACKAGE_DEPENDS "systemd, passwd, init-system-helpers (>= 1.58)")
set(CPACK_DEBIAN_READER_PACKAGE_CONTROL_EXTRA
    ${FIMA_PKG_SRC}/debian/postinst ${FIMA_PKG_SRC}/debian/prerm ${FIMA_PKG_SRC}/debian/postrm
    ${FIMA_PKG_SRC}/debian/conffiles)

# libfima-client2: the shared library, its shlibs file (what dpkg-shlibdeps of a program linked
# to it reads) and the ldconfig trigger.
set(CPACK_DEBIAN_CLIENT_LIB_PACKAGE_NAME libfima-client${FIMA_CLIENT_SOVERSION})
set(CPACK_DEBIAN_CLIENT_LIB_PACKAGE_SECTION libs)
# (GENERATE_SHLIBS has no per-package form: only a package with a shared library gets the file.)
set(CPACK_DEBIAN_PACKAGE_GENERATE_SHLIBS ON)
set(CPACK_DEBIAN_PACKAGE_GENERATE_SHLIBS_POLICY ">=")
set(CPACK_DEBIAN_CLIENT_LIB_PACKAGE_CONTROL_EXTRA ${FIMA_PKG_SRC}/client/libfima-client2/triggers
    ${FIMA_PKG_SRC}/client/libfima-client2/postinst ${FIMA_PKG_SRC}/client/libfima-client2/postrm)
fima_deb_description(CLIENT_LIB
    "FiMa-Reader stream client library\n"
    "The shared library of the client of FiMa-Reader's binary TCP stream, which\n"
    "AMR controllers use to receive each frame's payload, pose and docking\n"
    "offset: connection, version agreement, subscription, heartbeats, staleness\n"
    "and reconnection with back-off.")

# libfima-client-dev: exactly its library's version.
set(CPACK_DEBIAN_CLIENT_DEV_PACKAGE_NAME libfima-client-dev)
set(CPACK_DEBIAN_CLIENT_DEV_PACKAGE_SECTION libdevel)
set(CPACK_DEBIAN_CLIENT_DEV_PACKAGE_SHLIBDEPS OFF)
set(CPACK_DEBIAN_CLIENT_DEV_PACKAGE_DEPENDS
    "libfima-client${FIMA_CLIENT_SOVERSION} (= ${PROJECT_VERSION})")
fima_deb_description(CLIENT_DEV
    "FiMa-Reader stream client library (development files)\n"
    "Headers, the CMake package FimaClient (find_package(FimaClient), target\n"
    "FimaClient::fima_client) and the pkg-config file fima-client of the client\n"
    "of FiMa-Reader's binary TCP stream. C++20.")

# python3-fima-client: pure Python, byte-compiled on install as dh_python3 would.
set(CPACK_DEBIAN_PYTHON_CLIENT_PACKAGE_NAME python3-fima-client)
set(CPACK_DEBIAN_PYTHON_CLIENT_PACKAGE_SECTION python)
set(CPACK_DEBIAN_PYTHON_CLIENT_PACKAGE_ARCHITECTURE all)
set(CPACK_DEBIAN_PYTHON_CLIENT_PACKAGE_SHLIBDEPS OFF)
set(CPACK_DEBIAN_PYTHON_CLIENT_PACKAGE_DEPENDS "python3:any (>= 3.9)")
set(CPACK_DEBIAN_PYTHON_CLIENT_PACKAGE_CONTROL_EXTRA
    ${FIMA_PKG_SRC}/client/python3-fima-client/postinst ${FIMA_PKG_SRC}/client/python3-fima-client/prerm)
fima_deb_description(PYTHON_CLIENT
    "FiMa-Reader stream client (Python 3)\n"
    "The module fima_client: a client of FiMa-Reader's binary TCP stream for AMR\n"
    "controllers, with the standard library only: connection, subscription,\n"
    "heartbeats, staleness and reconnection with back-off, errors as exceptions.")
set(CPACK_SOURCE_IGNORE_FILES "/build.*/;/\\\\.git/")
include(CPack)
