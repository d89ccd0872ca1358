# libFuzzer targets (FIMA_BUILD_FUZZ=ON with clang): the stream's frame decoder. The protocol
# library is instrumented for coverage too, so the fuzzer sees inside the decoder.
if(NOT CMAKE_CXX_COMPILER_ID MATCHES "Clang")
  message(FATAL_ERROR "FIMA_BUILD_FUZZ needs clang (libFuzzer): configure with -DCMAKE_CXX_COMPILER=clang++")
endif()
set(_fima_fuzz_flags -fsanitize=fuzzer-no-link,address,undefined -fno-sanitize-recover=undefined -fno-omit-frame-pointer)
target_compile_options(fima_protocol PRIVATE ${_fima_fuzz_flags})

add_executable(fuzz_stream_decoder fuzz_stream_decoder.cpp)
target_include_directories(fuzz_stream_decoder PRIVATE ${PROJECT_SOURCE_DIR})
target_compile_options(fuzz_stream_decoder PRIVATE -fsanitize=fuzzer,address,undefined -fno-sanitize-recover=undefined)
target_link_options(fuzz_stream_decoder PRIVATE -fsanitize=fuzzer,address,undefined)
target_link_libraries(fuzz_stream_decoder PRIVATE fima::protocol fima_compile_options)

# cmake --build <dir> --target fuzz-stream [-- FUZZ_SECONDS=60]: runs the fuzzer from the golden
# frames (tests/data/protocol) as seeds; new inputs go to <dir>/fuzz-corpus, crashes to <dir>.
set(FIMA_FUZZ_SECONDS 60 CACHE STRING "Seconds the fuzz-stream target runs the fuzzer")
add_custom_target(fuzz-stream
  COMMAND ${CMAKE_COMMAND} -E make_directory ${CMAKE_BINARY_DIR}/fuzz-corpus
  COMMAND $<TARGET_FILE:fuzz_stream_decoder> -max_total_time=${FIMA_FUZZ_SECONDS} -max_len=4096
          -artifact_prefix=${CMAKE_BINARY_DIR}/ ${CMAKE_BINARY_DIR}/fuzz-corpus ${PROJECT_SOURCE_DIR}/tests/data/protocol
  DEPENDS fuzz_stream_decoder
  USES_TERMINAL)
