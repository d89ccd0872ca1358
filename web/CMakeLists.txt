# fima::web: the web UI (README.md): HTTP and WebSocket sessions (Boost.Beast), the REST API's
# handlers, access control, the live view, and the pages of static/ embedded in the program.
file(GLOB_RECURSE FIMA_WEB_ASSETS RELATIVE ${CMAKE_CURRENT_SOURCE_DIR}/static CONFIGURE_DEPENDS
     ${CMAKE_CURRENT_SOURCE_DIR}/static/*)
list(SORT FIMA_WEB_ASSETS)
set(FIMA_WEB_ASSETS_CPP ${CMAKE_CURRENT_BINARY_DIR}/web_assets_data.cpp)
list(TRANSFORM FIMA_WEB_ASSETS PREPEND ${CMAKE_CURRENT_SOURCE_DIR}/static/ OUTPUT_VARIABLE FIMA_WEB_ASSET_PATHS)
add_custom_command(OUTPUT ${FIMA_WEB_ASSETS_CPP}
  COMMAND ${CMAKE_COMMAND} -DINPUT=${CMAKE_CURRENT_SOURCE_DIR}/static "-DFILES=${FIMA_WEB_ASSETS}"
          -DOUTPUT=${FIMA_WEB_ASSETS_CPP} -P ${PROJECT_SOURCE_DIR}/cmake/EmbedFiles.cmake
  DEPENDS ${FIMA_WEB_ASSET_PATHS} ${PROJECT_SOURCE_DIR}/cmake/EmbedFiles.cmake
  COMMENT "Embedding the web UI's pages" VERBATIM)

find_package(fmt REQUIRED) # libfmt-dev (spdlog's): the settings API's messages
find_package(OpenSSL REQUIRED) # PBKDF2, the CSPRNG and SHA-256; TLS on the web port (libssl-dev)
add_library(fima_web
  api/access.cpp
  api/api_context.cpp
  api/backup.cpp
  api/calibration_wizard.cpp
  api/calibrations.cpp
  api/camera.cpp
  api/events.cpp
  api/markers.cpp
  api/metrics.cpp
  api/no_reads.cpp
  api/settings.cpp
  api/status.cpp
  authenticator.cpp
  event_throttle.cpp
  http_message.cpp
  http_server.cpp
  live_view.cpp
  metrics_exposition.cpp
  password_hash.cpp
  read_rate.cpp
  reader_metrics.cpp
  router.cpp
  running_settings.cpp
  static_assets.cpp
  tls_certificate.cpp
  web_api.cpp
  ${FIMA_WEB_ASSETS_CPP}
)
add_library(fima::web ALIAS fima_web)
target_include_directories(fima_web PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(fima_web
  PUBLIC fima::server Boost::headers nlohmann_json::nlohmann_json
  PRIVATE fima::core fima_compile_options OpenSSL::SSL OpenSSL::Crypto opencv_imgcodecs opencv_imgproc
          fmt::fmt)
