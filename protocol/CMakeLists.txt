# fima::protocol: wire formats as pure functions (../shared/ARCHITECTURE.md): the Modbus register
# map, the binary stream's frames. Knows core's value types only: no sockets, no threads.
add_library(fima_protocol
  modbus_map.cpp
  stream_frame.cpp
  stream_messages.cpp
)
add_library(fima::protocol ALIAS fima_protocol)
target_include_directories(fima_protocol PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(fima_protocol PRIVATE fima_compile_options ZLIB::ZLIB)
