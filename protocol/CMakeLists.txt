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

# The binary stream's client library for AMR controllers (docs/protocol.md): the one part of
# protocol/ with sockets, so its own target; Boost.Asio stays inside its .cpp.
add_library(fima_stream_client stream_client.cpp)
add_library(fima::stream_client ALIAS fima_stream_client)
find_package(Threads REQUIRED)
target_link_libraries(fima_stream_client PUBLIC fima::protocol PRIVATE fima_compile_options Boost::headers Threads::Threads)
