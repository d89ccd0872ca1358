find_package(spdlog REQUIRED) # the log-capturing tests (web: no secret in the log)
include(GoogleTest)

# Which tests a build defines (docs/ci.md):
# - the normal build: all of them;
# - FIMA_SANITIZE (ASan + UBSan, `make test-asan`): the unit tests, the black-box tests of the
#   program and one end-to-end smoke (e2e.Smoke), not the slow end-to-end, fault, browser and
#   packaging suites, which the normal build runs;
# - FIMA_TSAN (`make test-tsan`): only the test programs of the parts that run threads (marked
#   CONCURRENT below), built by the target fima_tsan_tests.
add_custom_target(fima_tsan_tests)

# fima_test(NAME [CONCURRENT] SOURCES ... [LIBS ...] [DEFINITIONS ...]): a GoogleTest program of
# tests/, its cases discovered into ctest. CONCURRENT: it tests code that runs threads, so the
# ThreadSanitizer build has it too.
function(fima_test name)
  cmake_parse_arguments(T "CONCURRENT" "" "SOURCES;LIBS;DEFINITIONS" ${ARGN})
  if(FIMA_TSAN AND NOT T_CONCURRENT)
    return()
  endif()
  add_executable(${name} ${T_SOURCES})
  target_include_directories(${name} PRIVATE ${PROJECT_SOURCE_DIR})
  target_compile_definitions(${name} PRIVATE FIMA_SOURCE_DIR="${PROJECT_SOURCE_DIR}" ${T_DEFINITIONS})
  target_link_libraries(${name} PRIVATE ${T_LIBS} fima_compile_options GTest::gtest_main)
  # The test code itself with line tables only in the normal build (-g1 after its -g): a failing
  # test reports through GoogleTest, and the variables' debug information is a third of these
  # files' compile time (docs/ci.md). The code under test keeps -g.
  target_compile_options(${name} PRIVATE $<$<CONFIG:RelWithDebInfo>:-g1>)
  gtest_discover_tests(${name} DISCOVERY_TIMEOUT 60)
  if(T_CONCURRENT)
    add_dependencies(fima_tsan_tests ${name})
  endif()
endfunction()

# Unit tests of core/, mirroring its folders (core/detect by symbology: aruco/, datamatrix/, dah/).
fima_test(fima_unit_tests
  SOURCES
  core/calib/test_calibration.cpp
  core/common/test_bounded_json.cpp
  core/common/test_csv.cpp
  core/common/test_image_decode.cpp
  core/detect/aruco/test_aruco_decoder.cpp
  core/detect/dah/test_marker_registry.cpp
  core/detect/dah/test_merged_outlines.cpp
  core/detect/dah/test_read_paths.cpp
  core/detect/datamatrix/test_dm_decoder.cpp
  core/detect/datamatrix/test_dm_joint.cpp
  core/detect/datamatrix/test_dm_photos.cpp
  core/detect/datamatrix/test_dm_registry.cpp
  core/detect/datamatrix/test_dm_soft.cpp
  core/detect/test_detector_real.cpp
  core/detect/test_detector_scenes.cpp
  core/detect/test_detector_stages.cpp
  core/detect/test_occluded_corners.cpp
  core/geometry/test_geometry.cpp
  core/marker/test_datamatrix_writer.cpp
  core/marker/test_marker_geometry.cpp
  core/marker/test_marker_ids.cpp
  core/marker/test_marker_render.cpp
  core/marker/test_marker_roundtrip.cpp
  core/marker/test_tag36h10.cpp
  core/pose/test_pattern_tracks.cpp
  core/pose/test_pose_validity.cpp
  core/pose/test_pose.cpp
  core/pose/test_projection.cpp
  support/peers.cpp
  LIBS fima::core opencv_imgcodecs ZXing::ZXing ZLIB::ZLIB PkgConfig::APRILTAG)

# Heap allocations per frame in steady state (a replaced, counting allocator: its own program).
fima_test(fima_alloc_tests SOURCES core/detect/test_detector_alloc.cpp support/alloc_counter.cpp LIBS fima::core)

# Unit tests of server/, a program per module (tests/server/), and of web/: threads, drivers
# through their seams, the pipeline, the listeners, the store, the web API through a real socket.
fima_test(fima_camera_tests
  SOURCES server/test_pixel_format.cpp server/test_replay_source.cpp server/test_simulated_camera.cpp
          server/test_v4l2_camera.cpp server/test_camera_list.cpp
  LIBS fima::server opencv_imgcodecs opencv_imgproc opencv_videoio)
fima_test(fima_light_tests CONCURRENT
  SOURCES server/test_capture_control.cpp server/test_exposure_controller.cpp server/test_lights.cpp
  LIBS fima::server)
fima_test(fima_pipeline_tests CONCURRENT
  SOURCES server/test_frame_pipeline.cpp server/test_frame_recorder.cpp server/test_result_bus.cpp
          server/test_rolling_stats.cpp server/test_degraded_image.cpp
  LIBS fima::server opencv_imgcodecs)
fima_test(fima_net_tests CONCURRENT
  SOURCES server/test_modbus_server.cpp server/test_reader_result_from_frame.cpp server/test_stream_server.cpp
  LIBS fima::server fima::stream_client PkgConfig::MODBUS)
fima_test(fima_store_tests CONCURRENT
  SOURCES server/test_store_crash.cpp server/test_store_data.cpp server/test_store_open.cpp
          server/test_store_settings.cpp server/test_store_users.cpp server/test_registry_watcher.cpp
          server/test_housekeeping.cpp
  LIBS fima::server)
# The fleet's registry (server/fleet/fleet_registry.hpp): the document's rules, its application to a
# store file, the detector following it, and the web API refusing edits while the fleet manages it.
fima_test(fima_fleet_registry_tests CONCURRENT
  SOURCES server/test_fleet_registry.cpp web/test_fleet_registry_api.cpp
  LIBS fima::fleet_registry fima::web fima::server spdlog::spdlog)
# The MQTT publisher (server/fleet/): Sparkplug B topics, ids, payloads decoded back with the
# generated classes, the sequence, aliases, NCMD decoding, broker URLs, the rate limit, the JSON
# mode (test_sparkplug.cpp, pure); the connection and the publisher against Debian's mosquitto on a
# free loopback port (test_sparkplug_publisher.cpp, threads).
fima_test(fima_sparkplug_tests SOURCES server/test_sparkplug.cpp LIBS fima::fleet fima_sparkplug_proto fima::server)
fima_test(fima_sparkplug_publisher_tests CONCURRENT
  SOURCES server/test_sparkplug_publisher.cpp
  LIBS fima::fleet fima_sparkplug_proto fima::server)
fima_test(fima_supervision_tests CONCURRENT
  SOURCES server/test_liveness_monitor.cpp server/test_systemd_notifier.cpp server/test_watchdog.cpp
  LIBS fima::server)
# The reader service's parts (server/service/): the capture loop, the camera selection, the intrinsics, the health rule.
fima_test(fima_service_tests CONCURRENT
  SOURCES server/test_capture_loop.cpp server/test_intrinsics.cpp server/test_camera_selection.cpp
          server/test_reader_health.cpp
  LIBS fima::server)
# The store's sessions, roles and event pages (test_store_sessions.cpp); the web API's markers, event
# pages, roles and sessions (test_admin_api.cpp).
fima_test(fima_admin_store_tests CONCURRENT SOURCES server/test_store_sessions.cpp LIBS fima::server)
fima_test(fima_admin_api_tests CONCURRENT
  SOURCES web/test_admin_api.cpp
  LIBS fima::web fima::server spdlog::spdlog)
fima_test(fima_web_tests CONCURRENT
  SOURCES web/test_web_api.cpp web/test_http_admission.cpp web/test_authenticator.cpp web/test_calibration_wizard.cpp
          web/test_live_view.cpp
  LIBS fima::web fima::server opencv_calib3d opencv_imgcodecs opencv_imgproc spdlog::spdlog)
# HTTPS on the web port (its TLS client is OpenSSL's, as the server's).
find_package(OpenSSL REQUIRED)
fima_test(fima_https_tests CONCURRENT
  SOURCES web/test_https.cpp
  LIBS fima::web fima::server OpenSSL::SSL OpenSSL::Crypto spdlog::spdlog)

# The settings as the service runs them, its restart, the warnings of a change that hurts reading
# (tests/web/test_settings_api.cpp through a socket; test_read_rate.cpp the pure rules).
fima_test(fima_settings_api_tests CONCURRENT
  SOURCES web/test_settings_api.cpp web/test_read_rate.cpp
  LIBS fima::web fima::server spdlog::spdlog)
# GET /metrics: the Prometheus exposition writer, the reader's metrics on it, and the route
# (web/metrics_exposition.hpp, web/reader_metrics.hpp, web/api/metrics.hpp).
fima_test(fima_metrics_tests CONCURRENT
  SOURCES web/test_metrics_exposition.cpp web/test_metrics_api.cpp
  LIBS fima::web fima::server spdlog::spdlog)
# The no-read image buffer (server/pipeline/no_read_buffer.hpp) and its HTTP API.
fima_test(fima_no_read_tests CONCURRENT
  SOURCES server/test_no_read_buffer.cpp web/test_no_reads_api.cpp
  LIBS fima::web fima::server opencv_imgcodecs opencv_imgproc spdlog::spdlog)

# Conformance tests of protocol/ (register map, stream frames).
fima_test(fima_protocol_tests
  SOURCES protocol/test_modbus_map.cpp protocol/test_stream_frame.cpp protocol/test_stream_golden.cpp
  LIBS fima::protocol)

# The evaluation's machinery (eval/): dataset and ground truth, readers, metrics, reports.
fima_test(fima_eval_tests SOURCES eval/test_docking.cpp eval/test_pose_validity.cpp eval/test_table1.cpp LIBS fima::eval opencv_imgproc)

if(FIMA_TSAN)
  return()
endif()

# The program the black-box tests run. A cross build (packaging/cross-arm64.sh) runs it under its
# emulator through a wrapper script: the tests start it with sh, and without binfmt_misc the
# kernel cannot start an arm64 program itself.
set(FIMA_TESTED_PROGRAM $<TARGET_FILE:fima>)
if(CMAKE_CROSSCOMPILING_EMULATOR)
  list(JOIN CMAKE_CROSSCOMPILING_EMULATOR " " _fima_emulator)
  file(GENERATE OUTPUT ${CMAKE_CURRENT_BINARY_DIR}/fima-emulated
       CONTENT "#!/bin/sh\nexec ${_fima_emulator} '$<TARGET_FILE:fima>' \"$@\"\n"
       FILE_PERMISSIONS OWNER_READ OWNER_WRITE OWNER_EXECUTE GROUP_READ GROUP_EXECUTE WORLD_READ WORLD_EXECUTE)
  set(FIMA_TESTED_PROGRAM ${CMAKE_CURRENT_BINARY_DIR}/fima-emulated)
endif()

# Black-box tests of the fima program.
# fima config's tests arrange and check stores through fima::server.
fima_test(fima_cli_tests
  SOURCES app/test_cli.cpp app/test_cli_config.cpp app/test_cli_eval.cpp app/test_cli_text.cpp support/cli_runner.cpp
          support/peers.cpp
  LIBS fima::core fima::server fima_cli_text nlohmann_json::nlohmann_json opencv_core opencv_imgcodecs opencv_aruco ZXing::ZXing
       PkgConfig::APRILTAG
  DEFINITIONS FIMA_BINARY="${FIMA_TESTED_PROGRAM}")
add_dependencies(fima_cli_tests fima)

# Black-box tests of `fima client` against a stream server in the test process.
fima_test(fima_stream_cli_tests SOURCES app/test_cli_client.cpp LIBS fima::server
  DEFINITIONS FIMA_BINARY="${FIMA_TESTED_PROGRAM}")
add_dependencies(fima_stream_cli_tests fima)

# End-to-end: the real `fima serve` on a replay, read by Debian's mbpoll and python3-pymodbus and by
# `fima client`, every value compared with `fima detect` on the same frame (tests/e2e). Debian's own
# Python (its pymodbus lives there), not whatever python3 comes first on PATH.
find_program(FIMA_SYSTEM_PYTHON3 python3 PATHS /usr/bin NO_DEFAULT_PATH REQUIRED)
if(FIMA_SANITIZE)
  # The sanitizer build's one end-to-end run: a served replay read once on each port (Modbus, the
  # stream, the web API's setup, login and status), then SIGTERM; any sanitizer report, leak or
  # other exit code than 0 fails it. The suites below run once, in the normal build.
  add_test(NAME e2e.Smoke
    COMMAND ${FIMA_SYSTEM_PYTHON3} ${CMAKE_CURRENT_SOURCE_DIR}/e2e/serve_e2e.py --fima $<TARGET_FILE:fima> Smoke)
  set_tests_properties(e2e.Smoke PROPERTIES TIMEOUT 300 LABELS e2e)
  return()
endif()
# Once, in the normal build (pure Python: nothing for a sanitizer). The Python client library (client/python/fima_client) against the golden frames: its decoder
# agrees field by field with the C++ one (tests/protocol/test_stream_golden.cpp).
add_test(NAME client.PythonGolden COMMAND ${FIMA_SYSTEM_PYTHON3} ${CMAKE_CURRENT_SOURCE_DIR}/client/test_fima_client_golden.py)
set_tests_properties(client.PythonGolden PROPERTIES TIMEOUT 60)
foreach(suite Modbus Stream PythonClient Reconnect ServeCommand SystemdNotify)
  add_test(NAME e2e.${suite}
    COMMAND ${FIMA_SYSTEM_PYTHON3} ${CMAKE_CURRENT_SOURCE_DIR}/e2e/serve_e2e.py --fima $<TARGET_FILE:fima> ${suite})
  set_tests_properties(e2e.${suite} PROPERTIES TIMEOUT 600 LABELS e2e)
endforeach()

# Faults survived by `fima serve` (tests/e2e/faults_e2e.py, docs/reliability.md "Faults"): the camera
# gone and back, a full disk and a read-only store (a tmpfs mount and the immutable attribute: as
# root, else skipped saying why), the store's file removed or replaced under the server and a full
# disk at start-up (a tmpfs: as root), kill -9 during settings writes, misbehaving clients on every port,
# SIGTERM under the soak's load; a replay emptied, finished, or with corrupt frames (issue 20); a
# dead fill light's dark frames raising the degraded-image alarm, the validity rule set live (issue 21);
# markers changed by `fima config` while serving.
foreach(suite StoreRemoved FullDiskAtStart
              CameraVanishes StoreUnwritable KillDuringWrites HostileClients SigtermUnderLoad SigtermDrains
              ReplayEmpties ReplayFinishes CorruptFrames DarkCamera PoseRule LiveRegistry TwoCameras)
  add_test(NAME e2e.Faults.${suite}
    COMMAND ${FIMA_SYSTEM_PYTHON3} ${CMAKE_CURRENT_SOURCE_DIR}/e2e/faults_e2e.py --fima $<TARGET_FILE:fima> ${suite})
  set_tests_properties(e2e.Faults.${suite} PROPERTIES TIMEOUT 600 LABELS "e2e;faults")
endforeach()

# MQTT to a broker (tests/e2e/mqtt_e2e.py, issue 27, docs/fleet.md): Debian's mosquitto on a free
# loopback port, `fima serve --camera sim --mqtt ...`, mosquitto_sub and a Sparkplug B decoder in
# python3-protobuf (its module generated by protoc from server/fleet/sparkplug_b.proto at test
# time): births, data, NCMD rebirth, the broker stopped and started again (Modbus and the stream
# timed meanwhile), SIGTERM's deaths, SIGKILL's will; the JSON mode.
foreach(suite Sparkplug Json)
  add_test(NAME e2e.Mqtt.${suite}
    COMMAND ${FIMA_SYSTEM_PYTHON3} ${CMAKE_CURRENT_SOURCE_DIR}/e2e/mqtt_e2e.py --fima $<TARGET_FILE:fima> ${suite})
  set_tests_properties(e2e.Mqtt.${suite} PROPERTIES TIMEOUT 300 LABELS "e2e;mqtt")
endforeach()

# Hostile clients against `fima serve` (tests/e2e/hostile_e2e.py, issue 19, docs/security.md): deep
# JSON, big and unauthenticated bodies, the login back-off and its timing, event and log flooding,
# slowloris, request smuggling, DNS rebinding and the first-start setup code, the live view's
# WebSocket limits, silent connections on the stream and Modbus ports, the audit trail; Modbus and
# the stream watched while the web port is attacked. One server per class, each class a test.
foreach(suite JsonBodies UnauthenticatedBodies Logins HttpConnections FirstStart LiveView Admission Audit)
  add_test(NAME e2e.Hostile.${suite}
    COMMAND ${FIMA_SYSTEM_PYTHON3} ${CMAKE_CURRENT_SOURCE_DIR}/e2e/hostile_e2e.py --fima $<TARGET_FILE:fima> ${suite})
  set_tests_properties(e2e.Hostile.${suite} PROPERTIES TIMEOUT 300 LABELS "e2e;hostile")
endforeach()

# GET /metrics scraped by Debian's Prometheus (tests/e2e/metrics_e2e.py, issue 27, docs/fleet.md
# "Prometheus"): promtool check metrics on the body and a scrape's CPU cost (Scrape), Prometheus'
# query API giving the simulated camera's read rate (PrometheusScrapes), the bearer token (Token).
foreach(suite Scrape PrometheusScrapes Token)
  add_test(NAME e2e.Metrics.${suite}
    COMMAND ${FIMA_SYSTEM_PYTHON3} ${CMAKE_CURRENT_SOURCE_DIR}/e2e/metrics_e2e.py --fima $<TARGET_FILE:fima> ${suite})
  set_tests_properties(e2e.Metrics.${suite} PROPERTIES TIMEOUT 120 LABELS "e2e;metrics")
endforeach()

# End-to-end in a real browser: Debian's chromium driven by playwright-core (npm ci from the
# committed package-lock.json into the build tree) against `fima serve` on the simulated camera
# (tests/e2e/web). Screenshots stay in the build tree (web-e2e-artifacts/). Without node, npm or
# chromium the test fails and says what to install; it never passes silently.
add_executable(fima_board_views support/board_views_tool.cpp)
target_include_directories(fima_board_views PRIVATE ${PROJECT_SOURCE_DIR})
target_link_libraries(fima_board_views PRIVATE fima::core fima_compile_options GTest::gtest opencv_imgcodecs)
set(FIMA_WEB_E2E_DIR ${CMAKE_CURRENT_BINARY_DIR}/web-e2e)
# The browser tests: web_e2e.mjs (e2e.WebBrowser) and each other *_e2e.mjs beside it, one ctest each
# (e2e.WebBrowser.<Name> for <name>_e2e.mjs), over the shared harness.mjs.
file(GLOB FIMA_WEB_E2E_FLOWS RELATIVE ${CMAKE_CURRENT_SOURCE_DIR}/e2e/web CONFIGURE_DEPENDS
     ${CMAKE_CURRENT_SOURCE_DIR}/e2e/web/*_e2e.mjs)
list(SORT FIMA_WEB_E2E_FLOWS)
foreach(f package.json package-lock.json web_e2e.mjs harness.mjs ${FIMA_WEB_E2E_FLOWS})
  configure_file(e2e/web/${f} ${FIMA_WEB_E2E_DIR}/${f} COPYONLY)
endforeach()
list(REMOVE_ITEM FIMA_WEB_E2E_FLOWS web_e2e.mjs)
find_program(FIMA_NODE node)
find_program(FIMA_NPM npm)
find_program(FIMA_CHROMIUM chromium PATHS /usr/bin)
if(FIMA_NODE AND FIMA_NPM AND FIMA_CHROMIUM)
  add_test(NAME e2e.WebBrowserSetup COMMAND ${FIMA_NPM} ci --prefix ${FIMA_WEB_E2E_DIR} --no-audit --no-fund)
  set_tests_properties(e2e.WebBrowserSetup PROPERTIES FIXTURES_SETUP fima_web_npm LABELS "e2e;browser" TIMEOUT 300)
  add_test(NAME e2e.WebBrowser
    COMMAND ${FIMA_NODE} ${FIMA_WEB_E2E_DIR}/web_e2e.mjs --fima $<TARGET_FILE:fima>
            --board-views $<TARGET_FILE:fima_board_views> --chromium ${FIMA_CHROMIUM}
            --artifacts ${CMAKE_BINARY_DIR}/web-e2e-artifacts)
  set_tests_properties(e2e.WebBrowser PROPERTIES FIXTURES_REQUIRED fima_web_npm LABELS "e2e;browser" TIMEOUT 300)
  foreach(f ${FIMA_WEB_E2E_FLOWS})
    string(REGEX REPLACE "_e2e\\.mjs$" "" flow ${f})
    string(SUBSTRING ${flow} 0 1 first)
    string(TOUPPER ${first} first)
    string(SUBSTRING ${flow} 1 -1 rest)
    set(flow ${first}${rest})
    add_test(NAME e2e.WebBrowser.${flow}
      COMMAND ${FIMA_NODE} ${FIMA_WEB_E2E_DIR}/${f} --fima $<TARGET_FILE:fima>
              --board-views $<TARGET_FILE:fima_board_views> --chromium ${FIMA_CHROMIUM}
              --artifacts ${CMAKE_BINARY_DIR}/web-e2e-artifacts)
    set_tests_properties(e2e.WebBrowser.${flow} PROPERTIES FIXTURES_REQUIRED fima_web_npm LABELS "e2e;browser" TIMEOUT 300)
  endforeach()
else()
  add_test(NAME e2e.WebBrowser COMMAND sh -c
    "echo 'e2e.WebBrowser: node, npm or chromium is missing (found: node=${FIMA_NODE} npm=${FIMA_NPM} chromium=${FIMA_CHROMIUM}): run packaging/install-deps.sh' >&2; exit 1")
  set_tests_properties(e2e.WebBrowser PROPERTIES LABELS "e2e;browser")
endif()

# The Debian packages (tests/packaging, docs/deploy.md): cpack in this build tree (the fixture),
# then their contents, lintian, systemd-analyze on the unit, an install, upgrade, removal and
# purge in a throwaway root, and the client packages installed there with the examples of
# docs/protocol.md §8 built against them and run against `fima serve`. Label packaging (`ctest -L packaging`). Not in the sanitizer builds:
# a package of an instrumented program is never shipped.
foreach(suite Build Contents ClientContents Lintian Unit Install Clients)
  add_test(NAME packaging.${suite}
    COMMAND ${FIMA_SYSTEM_PYTHON3} ${CMAKE_CURRENT_SOURCE_DIR}/packaging/package_test.py
            --build-dir ${PROJECT_BINARY_DIR} --version ${PROJECT_VERSION} ${suite})
  set_tests_properties(packaging.${suite} PROPERTIES LABELS packaging TIMEOUT 120)
endforeach()
set_tests_properties(packaging.Build PROPERTIES FIXTURES_SETUP fima_deb RESOURCE_LOCK fima_deb_file)
set_tests_properties(packaging.Contents packaging.ClientContents packaging.Lintian packaging.Unit packaging.Install
  packaging.Clients
  PROPERTIES FIXTURES_REQUIRED fima_deb)
