# fima::server: the appliance process's parts. It owns every thread and all mutable state
# (../shared/ARCHITECTURE.md): camera and light drivers, the frame pipeline, the result bus.
add_library(fima_server
  camera/camera_list.cpp
  camera/pixel_format.cpp
  camera/replay_source.cpp
  camera/simulated_camera.cpp
  camera/v4l2_camera.cpp
  camera/v4l2_device.cpp
  light/capture_control.cpp
  light/exposure_controller.cpp
  light/gpio_light.cpp
  light/light_driver.cpp
  light/pwm_light.cpp
  light/simulated_light.cpp
  net/modbus_server.cpp
  net/reader_result_from_frame.cpp
  net/stream_server.cpp
  pipeline/frame_pipeline.cpp
  pipeline/frame_recorder.cpp
  pipeline/frame_result_json.cpp
  pipeline/no_read_buffer.cpp
  pipeline/result_bus.cpp
  pipeline/degraded_image.cpp
  pipeline/rolling_stats.cpp
  service/camera_selection.cpp
  service/capture_loop.cpp
  service/housekeeping.cpp
  service/intrinsics.cpp
  service/reader_health.cpp
  service/registry_watcher.cpp
  service/watchdog.cpp
  store/calibration_json.cpp
  store/event_retention.cpp
  store/schema.cpp
  store/settings.cpp
  store/sqlite.cpp
  store/store.cpp
  store/store_backup.cpp
  store/store_events.cpp
  store/store_fleet.cpp
  store/store_internal.cpp
  store/store_registry.cpp
  store/store_users.cpp
  supervision/clock_sync.cpp
  supervision/liveness_monitor.cpp
  supervision/systemd_notifier.cpp
)
add_library(fima::server ALIAS fima_server)
target_include_directories(fima_server PUBLIC ${PROJECT_SOURCE_DIR})
find_package(Threads REQUIRED)
target_link_libraries(fima_server
  PUBLIC fima::core fima::protocol Threads::Threads nlohmann_json::nlohmann_json Boost::headers
  PRIVATE fima_compile_options opencv_imgcodecs opencv_videoio PkgConfig::GPIOD PkgConfig::MODBUS
  PkgConfig::SYSTEMD)
# The SQLite store (store/): Debian's libsqlite3-dev, with its built-in JSON functions.
find_package(SQLite3 REQUIRED)
target_link_libraries(fima_server PRIVATE SQLite::SQLite3)

# The fleet's parts (server/fleet/): the registry a fleet's document gives, the MQTT publisher.
add_subdirectory(fleet)
