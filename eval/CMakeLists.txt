# fima::eval: the paper's experiments reproduced on synthetic data (docs/evaluation.md). Above
# core (it writes and reads dataset folders, which core does not), below app.
add_library(fima_eval
  camera_model.cpp
  docking.cpp
  pose_validity.cpp
  dataset.cpp
  metrics.cpp
  readers.cpp
  report.cpp
  table1.cpp
)
add_library(fima::eval ALIAS fima_eval)
target_include_directories(fima_eval PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(fima_eval PUBLIC fima::core nlohmann_json::nlohmann_json PRIVATE fima_compile_options opencv_imgcodecs)
