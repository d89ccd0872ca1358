# libFuzzer targets (FIMA_BUILD_FUZZ=ON with clang; tests/fuzz/README.md). The libraries under test
# are instrumented for coverage and ASan+UBSan too, so the fuzzer sees inside them.
# Without FIMA_BUILD_FUZZ (the normal build adds this folder EXCLUDE_FROM_ALL), each target is an
# object library that is not built: its compile command is in compile_commands.json, with the
# include folders of what it links (the generated Sparkplug header among them), for clang-tidy.
if(FIMA_BUILD_FUZZ)
  if(NOT CMAKE_CXX_COMPILER_ID MATCHES "Clang")
    message(FATAL_ERROR "FIMA_BUILD_FUZZ needs clang (libFuzzer): configure with -DCMAKE_CXX_COMPILER=clang++")
  endif()
  set(_fima_fuzz_flags -fsanitize=fuzzer-no-link,address,undefined -fno-sanitize-recover=undefined -fno-omit-frame-pointer)
  foreach(_lib fima_protocol fima_core fima_server fima_web fima_fleet_registry fima_fleet fima_fleet_names)
    target_compile_options(${_lib} PRIVATE ${_fima_fuzz_flags})
  endforeach()
endif()

# The targets that call into libraries the sanitizer build does not instrument (OpenCV's decoders,
# ZXing, libmodbus, protobuf): in the normal build each is also NAME_replay (replay_main.cpp, built
# with the rest), and the test valgrind.NAME replays its checked-in corpus under valgrind, which
# sees a write past a buffer inside those libraries where ASan does not (docs/ci.md). Not in a cross
# build: valgrind runs host programs.
set(FIMA_FUZZ_REPLAYED fuzz_image_decode fuzz_dm_box fuzz_modbus_request fuzz_sparkplug_ncmd)
find_program(FIMA_VALGRIND valgrind)

# fima_fuzz_target(NAME LIBS...): the target NAME from NAME.cpp, linking LIBS.
function(fima_fuzz_target name)
  if(FIMA_BUILD_FUZZ)
    add_executable(${name} ${name}.cpp)
    target_compile_options(${name} PRIVATE -fsanitize=fuzzer,address,undefined -fno-sanitize-recover=undefined)
    target_link_options(${name} PRIVATE -fsanitize=fuzzer,address,undefined)
  else()
    add_library(${name} OBJECT ${name}.cpp)
  endif()
  target_include_directories(${name} PRIVATE ${PROJECT_SOURCE_DIR})
  target_link_libraries(${name} PRIVATE fima_compile_options ${ARGN})
  if(NOT FIMA_BUILD_FUZZ AND NOT FIMA_SANITIZE AND NOT FIMA_TSAN AND NOT CMAKE_CROSSCOMPILING AND FIMA_BUILD_TESTS
     AND name IN_LIST FIMA_FUZZ_REPLAYED)
    add_executable(${name}_replay ${name}.cpp replay_main.cpp)
    set_target_properties(${name}_replay PROPERTIES EXCLUDE_FROM_ALL OFF)
    target_include_directories(${name}_replay PRIVATE ${PROJECT_SOURCE_DIR})
    target_link_libraries(${name}_replay PRIVATE fima_compile_options ${ARGN})
    if(FIMA_VALGRIND)
      add_test(NAME valgrind.${name}
        COMMAND ${FIMA_VALGRIND} -q --error-exitcode=9 $<TARGET_FILE:${name}_replay> ${CMAKE_CURRENT_SOURCE_DIR}/corpus/${name})
    else()
      add_test(NAME valgrind.${name} COMMAND sh -c
        "echo 'valgrind.${name}: valgrind is missing: run packaging/install-deps.sh' >&2; exit 1")
    endif()
    set_tests_properties(valgrind.${name} PROPERTIES TIMEOUT 600 LABELS valgrind)
  endif()
endfunction()

# The targets and what each links; the seed corpus of each is tests/fuzz/corpus/<target>/.
set(FIMA_FUZZ_TARGETS fuzz_stream_decoder fuzz_modbus_request fuzz_http_request fuzz_settings_json fuzz_image_decode
    fuzz_bounded_json fuzz_fleet_registry fuzz_sparkplug_ncmd fuzz_dm_box)
# What the fuzz-run target runs: every target.
set(FIMA_FUZZ_RUN ${FIMA_FUZZ_TARGETS})
fima_fuzz_target(fuzz_stream_decoder fima::protocol)
fima_fuzz_target(fuzz_modbus_request fima::server PkgConfig::MODBUS)
fima_fuzz_target(fuzz_http_request fima::web fima::server)
fima_fuzz_target(fuzz_settings_json fima::server)
fima_fuzz_target(fuzz_image_decode fima::core opencv_imgcodecs)
fima_fuzz_target(fuzz_bounded_json fima::core)
fima_fuzz_target(fuzz_dm_box fima::core)
fima_fuzz_target(fuzz_fleet_registry fima::fleet_registry fima::server)
fima_fuzz_target(fuzz_sparkplug_ncmd fima::fleet fima_sparkplug_proto)
if(NOT FIMA_BUILD_FUZZ)
  return()
endif()
add_custom_target(fuzz-targets DEPENDS ${FIMA_FUZZ_TARGETS})

# cmake --build <dir> --target fuzz-run [-- FUZZ_SECONDS=N]: every target for FIMA_FUZZ_SECONDS
# from a scratch copy of its seed corpus (tests/fuzz/run.sh; the checked-in corpus is read only).
set(FIMA_FUZZ_SECONDS 30 CACHE STRING "Seconds each fuzz target runs in the fuzz-run target")
add_custom_target(fuzz-run
  COMMAND ${PROJECT_SOURCE_DIR}/tests/fuzz/run.sh ${CMAKE_CURRENT_BINARY_DIR} ${FIMA_FUZZ_SECONDS} ${FIMA_FUZZ_RUN}
  DEPENDS ${FIMA_FUZZ_TARGETS}
  USES_TERMINAL)
