find_package(spdlog REQUIRED) # the log-capturing tests (web: no secret in the log)
include(GoogleTest)

# Unit tests of core/, mirroring its folders.
add_executable(fima_unit_tests
  core/test_calibration.cpp
  core/test_csv.cpp
  core/test_datamatrix_writer.cpp
  core/test_detector_real.cpp
  core/test_detector_scenes.cpp
  core/test_detector_stages.cpp
  core/test_image_decode.cpp
  core/test_dm_joint.cpp
  core/test_dm_registry.cpp
  core/test_merged_outlines.cpp
  core/test_marker_geometry.cpp
  core/test_marker_ids.cpp
  core/test_marker_registry.cpp
  core/test_marker_render.cpp
  core/test_marker_roundtrip.cpp
  core/test_occluded_corners.cpp
  core/test_pattern_tracks.cpp
  core/test_pose.cpp
  core/test_projection.cpp
  core/test_read_paths.cpp
  core/test_tag36h10.cpp
  support/peers.cpp
)
target_include_directories(fima_unit_tests PRIVATE ${PROJECT_SOURCE_DIR})
target_compile_definitions(fima_unit_tests PRIVATE FIMA_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
target_link_libraries(fima_unit_tests PRIVATE fima::core fima_compile_options GTest::gtest_main
  opencv_imgcodecs ZXing::ZXing ZLIB::ZLIB PkgConfig::APRILTAG)
gtest_discover_tests(fima_unit_tests DISCOVERY_TIMEOUT 60)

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
add_executable(fima_cli_tests app/test_cli.cpp app/test_cli_config.cpp app/test_cli_eval.cpp support/cli_runner.cpp
  support/peers.cpp)
target_include_directories(fima_cli_tests PRIVATE ${PROJECT_SOURCE_DIR})
target_compile_definitions(fima_cli_tests PRIVATE FIMA_BINARY="${FIMA_TESTED_PROGRAM}")
target_link_libraries(fima_cli_tests PRIVATE fima::core fima::server fima_compile_options GTest::gtest_main
  nlohmann_json::nlohmann_json opencv_core opencv_imgcodecs opencv_aruco ZXing::ZXing PkgConfig::APRILTAG)
add_dependencies(fima_cli_tests fima)
gtest_discover_tests(fima_cli_tests DISCOVERY_TIMEOUT 60)

# Heap allocations per frame in steady state (a replaced, counting allocator: its own executable).
add_executable(fima_alloc_tests core/test_detector_alloc.cpp support/alloc_counter.cpp)
target_include_directories(fima_alloc_tests PRIVATE ${PROJECT_SOURCE_DIR})
target_link_libraries(fima_alloc_tests PRIVATE fima::core fima_compile_options GTest::gtest_main)
gtest_discover_tests(fima_alloc_tests DISCOVERY_TIMEOUT 60)

# Unit tests of server/ (threads, drivers through their seams, the pipeline).
add_executable(fima_server_tests
  server/test_capture_control.cpp
  server/test_exposure_controller.cpp
  server/test_lights.cpp
  server/test_pixel_format.cpp
  server/test_replay_source.cpp
  server/test_simulated_camera.cpp
  server/test_v4l2_camera.cpp
  server/test_frame_pipeline.cpp
  server/test_frame_recorder.cpp
  server/test_modbus_server.cpp
  server/test_reader_result_from_frame.cpp
  server/test_result_bus.cpp
  server/test_rolling_stats.cpp
  server/test_stream_server.cpp
  server/test_store_crash.cpp
  server/test_store_data.cpp
  server/test_store_open.cpp
  server/test_store_settings.cpp
  server/test_store_users.cpp
  server/test_liveness_monitor.cpp
  server/test_systemd_notifier.cpp
  web/test_web_api.cpp
)
# The web UI's API tests (tests/web) join the server's: they run sessions, worker and live-view
# threads, so they belong under TSan too.
target_include_directories(fima_server_tests PRIVATE ${PROJECT_SOURCE_DIR})
target_compile_definitions(fima_server_tests PRIVATE FIMA_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
target_link_libraries(fima_server_tests PRIVATE fima::web fima::core fima::server fima::stream_client fima_compile_options GTest::gtest_main PkgConfig::MODBUS opencv_calib3d opencv_imgcodecs opencv_imgproc spdlog::spdlog)
gtest_discover_tests(fima_server_tests DISCOVERY_TIMEOUT 60)

# Black-box tests of `fima client` against a stream server in the test process.
add_executable(fima_stream_cli_tests app/test_cli_client.cpp)
target_include_directories(fima_stream_cli_tests PRIVATE ${PROJECT_SOURCE_DIR})
target_compile_definitions(fima_stream_cli_tests PRIVATE FIMA_BINARY="${FIMA_TESTED_PROGRAM}")
target_link_libraries(fima_stream_cli_tests PRIVATE fima::server fima_compile_options GTest::gtest_main)
add_dependencies(fima_stream_cli_tests fima)
gtest_discover_tests(fima_stream_cli_tests DISCOVERY_TIMEOUT 60)

# Conformance tests of protocol/ (register map, stream frames).
add_executable(fima_protocol_tests protocol/test_modbus_map.cpp protocol/test_stream_frame.cpp
  protocol/test_stream_golden.cpp)
target_include_directories(fima_protocol_tests PRIVATE ${PROJECT_SOURCE_DIR})
target_compile_definitions(fima_protocol_tests PRIVATE FIMA_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
target_link_libraries(fima_protocol_tests PRIVATE fima::protocol fima_compile_options GTest::gtest_main)
gtest_discover_tests(fima_protocol_tests DISCOVERY_TIMEOUT 60)

# End-to-end: the real `fima serve` on a replay, read by Debian's mbpoll and python3-pymodbus and by
# `fima client`, every value compared with `fima detect` on the same frame (tests/e2e). Debian's own
# Python (its pymodbus lives there), not whatever python3 comes first on PATH.
find_program(FIMA_SYSTEM_PYTHON3 python3 PATHS /usr/bin NO_DEFAULT_PATH REQUIRED)
# e2e.SystemdNotify is not in the sanitizer builds: its 2 s watchdog under ASan's slowdown would
# time the sanitizer, not the reader (the notifier and liveness code run under ASan in their
# unit tests, SystemdNotifierTest and LivenessMonitor).
set(FIMA_E2E_SUITES Modbus Stream ServeCommand)
if(NOT FIMA_SANITIZE AND NOT FIMA_TSAN)
  list(APPEND FIMA_E2E_SUITES SystemdNotify)
endif()
foreach(suite ${FIMA_E2E_SUITES})
  add_test(NAME e2e.${suite}
    COMMAND ${FIMA_SYSTEM_PYTHON3} ${CMAKE_CURRENT_SOURCE_DIR}/e2e/serve_e2e.py --fima $<TARGET_FILE:fima> ${suite})
  set_tests_properties(e2e.${suite} PROPERTIES TIMEOUT 600)
endforeach()

# Faults survived by `fima serve` (tests/e2e/faults_e2e.py, docs/reliability.md "Faults"): the camera
# gone and back, a full disk and a read-only store (a tmpfs mount and the immutable attribute: as
# root, else skipped saying why), kill -9 during settings writes, misbehaving clients on every port,
# SIGTERM under the soak's load. Each waits on conditions only, so they run under the sanitizers too.
foreach(suite CameraVanishes StoreUnwritable KillDuringWrites HostileClients SigtermUnderLoad)
  add_test(NAME e2e.Faults.${suite}
    COMMAND ${FIMA_SYSTEM_PYTHON3} ${CMAKE_CURRENT_SOURCE_DIR}/e2e/faults_e2e.py --fima $<TARGET_FILE:fima> ${suite})
  set_tests_properties(e2e.Faults.${suite} PROPERTIES TIMEOUT 600 LABELS "e2e;faults")
endforeach()

# End-to-end in a real browser: Debian's chromium driven by playwright-core (npm ci from the
# committed package-lock.json into the build tree) against `fima serve` on the simulated camera
# (tests/e2e/web). Screenshots stay in the build tree (web-e2e-artifacts/). Without node, npm or
# chromium the test fails and says what to install; it never passes silently.
add_executable(fima_board_views support/board_views_tool.cpp)
target_include_directories(fima_board_views PRIVATE ${PROJECT_SOURCE_DIR})
target_link_libraries(fima_board_views PRIVATE fima::core fima_compile_options GTest::gtest opencv_imgcodecs)
set(FIMA_WEB_E2E_DIR ${CMAKE_CURRENT_BINARY_DIR}/web-e2e)
foreach(f package.json package-lock.json web_e2e.mjs)
  configure_file(e2e/web/${f} ${FIMA_WEB_E2E_DIR}/${f} COPYONLY)
endforeach()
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
else()
  add_test(NAME e2e.WebBrowser COMMAND sh -c
    "echo 'e2e.WebBrowser: node, npm or chromium is missing (found: node=${FIMA_NODE} npm=${FIMA_NPM} chromium=${FIMA_CHROMIUM}): run packaging/install-deps.sh' >&2; exit 1")
  set_tests_properties(e2e.WebBrowser PROPERTIES LABELS "e2e;browser")
endif()

# The evaluation's machinery (eval/): dataset and ground truth, readers, metrics, reports.
add_executable(fima_eval_tests eval/test_docking.cpp eval/test_table1.cpp)
target_include_directories(fima_eval_tests PRIVATE ${PROJECT_SOURCE_DIR})
target_link_libraries(fima_eval_tests PRIVATE fima::eval fima_compile_options GTest::gtest_main opencv_imgproc)
gtest_discover_tests(fima_eval_tests DISCOVERY_TIMEOUT 60)

# The Debian package (tests/packaging, docs/deploy.md): cpack in this build tree (the fixture),
# then its contents, lintian, systemd-analyze on the unit, and an install, upgrade, removal and
# purge in a throwaway root. Label packaging (`ctest -L packaging`); about a minute together.
# Not in the sanitizer builds (make test-asan, test-tsan): a package of an instrumented program
# is never shipped, and the normal build's `make test` runs these.
if(NOT FIMA_SANITIZE AND NOT FIMA_TSAN)
foreach(suite Build Contents Lintian Unit Install)
  add_test(NAME packaging.${suite}
    COMMAND ${FIMA_SYSTEM_PYTHON3} ${CMAKE_CURRENT_SOURCE_DIR}/packaging/package_test.py
            --build-dir ${PROJECT_BINARY_DIR} --version ${PROJECT_VERSION} ${suite})
  set_tests_properties(packaging.${suite} PROPERTIES LABELS packaging TIMEOUT 120)
endforeach()
set_tests_properties(packaging.Build PROPERTIES FIXTURES_SETUP fima_deb RESOURCE_LOCK fima_deb_file)
set_tests_properties(packaging.Contents packaging.Lintian packaging.Unit packaging.Install
  PROPERTIES FIXTURES_REQUIRED fima_deb)
endif()
