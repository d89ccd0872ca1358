# libFuzzer targets (FIMA_BUILD_FUZZ=ON with clang; tests/fuzz/README.md). The libraries under test
# are instrumented for coverage and ASan+UBSan too, so the fuzzer sees inside them.
if(NOT CMAKE_CXX_COMPILER_ID MATCHES "Clang")
  message(FATAL_ERROR "FIMA_BUILD_FUZZ needs clang (libFuzzer): configure with -DCMAKE_CXX_COMPILER=clang++")
endif()
set(_fima_fuzz_flags -fsanitize=fuzzer-no-link,address,undefined -fno-sanitize-recover=undefined -fno-omit-frame-pointer)
foreach(_lib fima_protocol fima_core fima_server fima_web fima_fleet_registry fima_fleet fima_fleet_names)
  target_compile_options(${_lib} PRIVATE ${_fima_fuzz_flags})
endforeach()

# The targets and what each links; the seed corpus of each is tests/fuzz/corpus/<target>/.
set(FIMA_FUZZ_TARGETS fuzz_stream_decoder fuzz_modbus_request fuzz_http_request fuzz_settings_json fuzz_image_decode
    fuzz_bounded_json fuzz_fleet_registry fuzz_sparkplug_ncmd)
# What the fuzz-run target runs: every target.
set(FIMA_FUZZ_RUN ${FIMA_FUZZ_TARGETS})
add_executable(fuzz_stream_decoder fuzz_stream_decoder.cpp)
target_link_libraries(fuzz_stream_decoder PRIVATE fima::protocol)
add_executable(fuzz_modbus_request fuzz_modbus_request.cpp)
target_link_libraries(fuzz_modbus_request PRIVATE fima::server PkgConfig::MODBUS)
add_executable(fuzz_http_request fuzz_http_request.cpp)
target_link_libraries(fuzz_http_request PRIVATE fima::web fima::server)
add_executable(fuzz_settings_json fuzz_settings_json.cpp)
target_link_libraries(fuzz_settings_json PRIVATE fima::server)
add_executable(fuzz_image_decode fuzz_image_decode.cpp)
target_link_libraries(fuzz_image_decode PRIVATE fima::core opencv_imgcodecs)
add_executable(fuzz_bounded_json fuzz_bounded_json.cpp)
target_link_libraries(fuzz_bounded_json PRIVATE fima::core)
add_executable(fuzz_fleet_registry fuzz_fleet_registry.cpp)
target_link_libraries(fuzz_fleet_registry PRIVATE fima::fleet_registry fima::server)
add_executable(fuzz_sparkplug_ncmd fuzz_sparkplug_ncmd.cpp)
target_link_libraries(fuzz_sparkplug_ncmd PRIVATE fima::fleet fima_sparkplug_proto)
foreach(_t ${FIMA_FUZZ_TARGETS})
  target_include_directories(${_t} PRIVATE ${PROJECT_SOURCE_DIR})
  target_compile_options(${_t} PRIVATE -fsanitize=fuzzer,address,undefined -fno-sanitize-recover=undefined)
  target_link_options(${_t} PRIVATE -fsanitize=fuzzer,address,undefined)
  target_link_libraries(${_t} PRIVATE fima_compile_options)
endforeach()
add_custom_target(fuzz-targets DEPENDS ${FIMA_FUZZ_TARGETS})

# cmake --build <dir> --target fuzz-run [-- FUZZ_SECONDS=N]: every target for FIMA_FUZZ_SECONDS
# from a scratch copy of its seed corpus (tests/fuzz/run.sh; the checked-in corpus is read only).
set(FIMA_FUZZ_SECONDS 30 CACHE STRING "Seconds each fuzz target runs in the fuzz-run target")
add_custom_target(fuzz-run
  COMMAND ${PROJECT_SOURCE_DIR}/tests/fuzz/run.sh ${CMAKE_CURRENT_BINARY_DIR} ${FIMA_FUZZ_SECONDS} ${FIMA_FUZZ_RUN}
  DEPENDS ${FIMA_FUZZ_TARGETS}
  USES_TERMINAL)
