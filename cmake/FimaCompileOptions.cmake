# Warnings and sanitizers shared by every FiMa target: link `fima_compile_options` privately.
add_library(fima_compile_options INTERFACE)
target_compile_options(fima_compile_options INTERFACE -Wall -Wextra -Wpedantic -Wshadow
                       -Wnon-virtual-dtor -Wcast-align -Woverloaded-virtual)
if(FIMA_WERROR)
  target_compile_options(fima_compile_options INTERFACE -Werror)
endif()
# Debian's ZXing 1.4 headers need this to speak UTF-8 std::string (see ../shared/FINDINGS.md).
target_compile_definitions(fima_compile_options INTERFACE ZX_USE_UTF8)

if(FIMA_SANITIZE)
  set(_fima_san -fsanitize=address,undefined -fno-sanitize-recover=undefined -fno-omit-frame-pointer)
  # -O1, as the sanitizers' own documentation recommends: stack traces stay exact (no inlining
  # across frames, frame pointers kept), and the suite runs several times faster than at -O0.
  # It comes after CMAKE_CXX_FLAGS_<CONFIG> on the command line. -g1: line tables and functions,
  # what a sanitizer's report needs, without the variables' locations (a third of the compile
  # time; docs/ci.md).
  target_compile_options(fima_compile_options INTERFACE ${_fima_san} -O1 -g1 -fno-optimize-sibling-calls)
  target_link_options(fima_compile_options INTERFACE ${_fima_san})
endif()
if(FIMA_TSAN)
  # -O1 and -g1 as for the sanitizers above: TSan's reports need line tables, not variables.
  target_compile_options(fima_compile_options INTERFACE -fsanitize=thread -fno-omit-frame-pointer -O1 -g1)
  # GCC warns that TSan does not model the std::atomic_thread_fence in Boost.Asio's handler
  # invocation (-Wtsan); Asio hands handlers over under its scheduler's mutex, which TSan does see.
  if(CMAKE_CXX_COMPILER_ID STREQUAL "GNU")
    target_compile_options(fima_compile_options INTERFACE -Wno-tsan)
  endif()
  target_link_options(fima_compile_options INTERFACE -fsanitize=thread)
endif()
