# fima_install_strip_notes(<path under the install prefix> COMPONENT <component>): a stripped install
# (cpack's CPACK_STRIP_FILES, `cmake --install --strip`) also drops the compiler's .comment and .note
# sections from that installed binary, as dh_strip does (lintian's binary-has-unneeded-section).
function(fima_install_strip_notes path)
  cmake_parse_arguments(PARSE_ARGV 1 arg "" "COMPONENT" "")
  install(CODE "
    if(CMAKE_INSTALL_DO_STRIP)
      execute_process(COMMAND \"${CMAKE_OBJCOPY}\" --remove-section=.comment --remove-section=.note
                              \"\$ENV{DESTDIR}\${CMAKE_INSTALL_PREFIX}/${path}\" RESULT_VARIABLE rc)
      if(NOT rc EQUAL 0)
        message(FATAL_ERROR \"objcopy could not strip .comment from ${path}\")
      endif()
    endif()" COMPONENT ${arg_COMPONENT})
endfunction()
