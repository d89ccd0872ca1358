# The fima program: main, its subcommands, and the wiring of the appliance (fima::service, also
# linked by the server benchmark and tests).
configure_file(version.hpp.in ${CMAKE_CURRENT_BINARY_DIR}/generated/app/version.hpp @ONLY)
find_package(spdlog REQUIRED)
add_library(fima_service STATIC reader_service.cpp reader_service_fleet.cpp reader_service_metrics.cpp web_ui.cpp)
add_library(fima::service ALIAS fima_service)
target_include_directories(fima_service PUBLIC ${PROJECT_SOURCE_DIR})
target_include_directories(fima_service PRIVATE ${CMAKE_CURRENT_BINARY_DIR}/generated) # version.hpp
target_link_libraries(fima_service PUBLIC fima::server fima::web spdlog::spdlog PRIVATE fima::core fima_compile_options)
target_link_libraries(fima_service PUBLIC fima::fleet) # the MQTT publisher (app/reader_service_fleet.cpp)
target_link_libraries(fima_service PUBLIC fima::fleet_registry) # the fleet's registry (server/fleet/fleet_registry.hpp)

# The command line's text output and time parsing (app/cli_text.hpp): its own target for its tests.
add_library(fima_cli_text STATIC cli_text.cpp)
target_include_directories(fima_cli_text PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(fima_cli_text PUBLIC nlohmann_json::nlohmann_json PRIVATE fima_compile_options)

add_executable(fima
  main.cpp
  cli_support.cpp
  cmd_calibrate.cpp
  cmd_client.cpp
  cmd_config.cpp
  cmd_demo.cpp
  cmd_detect.cpp
  cmd_eval.cpp
  cmd_generate.cpp
  cmd_serve.cpp
  cmd_simulate.cpp
  progress_bar.cpp
)
target_include_directories(fima PRIVATE ${CMAKE_CURRENT_BINARY_DIR}/generated)
target_link_libraries(fima PRIVATE fima::stream_client nlohmann_json::nlohmann_json fima_cli_text) # fima client
target_link_libraries(fima PRIVATE fima::core fima_compile_options CLI11::CLI11 opencv_imgcodecs)
target_link_libraries(fima PRIVATE fima::service) # fima serve, fima config (fima::server)
target_link_libraries(fima PRIVATE fima::eval ZLIB::ZLIB) # fima eval (ZLIB: its --resume fingerprint)
# Immediate binding (lintian's hardening-no-bindnow): the whole GOT read-only after start-up.
target_link_options(fima PRIVATE LINKER:-z,relro,-z,now)
install(TARGETS fima RUNTIME DESTINATION bin)
fima_install_strip_notes(bin/fima COMPONENT reader)
