# The fima program: main, its subcommands, and (later) the wiring of server and web.
configure_file(version.hpp.in ${CMAKE_CURRENT_BINARY_DIR}/generated/app/version.hpp @ONLY)
add_executable(fima
  main.cpp
  cli_support.cpp
  cmd_calibrate.cpp
  cmd_client.cpp
  cmd_config.cpp
  cmd_demo.cpp
  cmd_detect.cpp
  cmd_generate.cpp
  cmd_serve.cpp
  reader_service.cpp
)
target_include_directories(fima PRIVATE ${CMAKE_CURRENT_BINARY_DIR}/generated)
target_link_libraries(fima PRIVATE fima::stream_client nlohmann_json::nlohmann_json) # fima client
target_link_libraries(fima PRIVATE fima::core fima_compile_options CLI11::CLI11 opencv_imgcodecs)
find_package(spdlog REQUIRED)
target_link_libraries(fima PRIVATE fima::server spdlog::spdlog) # fima serve, fima config
install(TARGETS fima RUNTIME DESTINATION bin)
