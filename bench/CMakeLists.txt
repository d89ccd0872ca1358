# Benchmarks: each prints ratios against peers measured in the same run (never a timed test).
add_executable(fima_bench detector_bench.cpp ${PROJECT_SOURCE_DIR}/tests/support/alloc_counter.cpp)
target_include_directories(fima_bench PRIVATE ${PROJECT_SOURCE_DIR})
target_link_libraries(fima_bench PRIVATE fima::core fima_compile_options ZXing::ZXing PkgConfig::APRILTAG)

# Pose accuracy on rendered frames at known poses (errors, not times).
add_executable(fima_pose_bench pose_bench.cpp)
target_include_directories(fima_pose_bench PRIVATE ${PROJECT_SOURCE_DIR})
target_link_libraries(fima_pose_bench PRIVATE fima::core fima_compile_options opencv_aruco opencv_calib3d)

# Throughput and latency of the frame pipeline on replayed frames (ratios against 1 worker).
add_executable(fima_pipeline_bench pipeline_bench.cpp)
target_include_directories(fima_pipeline_bench PRIVATE ${PROJECT_SOURCE_DIR})
target_link_libraries(fima_pipeline_bench PRIVATE fima::server fima_compile_options)

# Capture-to-client latency of the running service (Modbus poller, 1 and 16 stream subscribers).
add_executable(fima_server_bench server_bench.cpp)
target_include_directories(fima_server_bench PRIVATE ${PROJECT_SOURCE_DIR})
target_link_libraries(fima_server_bench PRIVATE fima::service fima::stream_client fima_compile_options PkgConfig::MODBUS
                                                opencv_imgcodecs)

# Detection rate per read path (the paper's rule, dmbox, ids+registry) on rendered frames: rates
# and wrong reads, not times.
add_executable(fima_read_paths_eval read_paths_eval.cpp)
target_include_directories(fima_read_paths_eval PRIVATE ${PROJECT_SOURCE_DIR})
target_link_libraries(fima_read_paths_eval PRIVATE fima::core fima_compile_options)

# Registry-less reads per payload kind on the evaluation's infrared views (issue 26's set): rates
# and wrong reads, not times.
add_executable(fima_registryless_eval registryless_eval.cpp)
target_include_directories(fima_registryless_eval PRIVATE ${PROJECT_SOURCE_DIR})
target_link_libraries(fima_registryless_eval PRIVATE fima::eval fima_compile_options)

# The detector against OpenCV's ArUco on the evaluation's kind of infrared views: time ratios.
add_executable(fima_eval_frames_bench eval_frames_bench.cpp)
target_include_directories(fima_eval_frames_bench PRIVATE ${PROJECT_SOURCE_DIR})
target_link_libraries(fima_eval_frames_bench PRIVATE fima::eval fima_compile_options opencv_aruco)

# Docking approaches through the frame pipeline: valid poses after the first lock per read-path
# set (paper + dmbox, + ids+registry, + tracked), clean and occluded; rates, not times.
add_executable(fima_sequence_eval sequence_eval.cpp)
target_include_directories(fima_sequence_eval PRIVATE ${PROJECT_SOURCE_DIR})
target_link_libraries(fima_sequence_eval PRIVATE fima::server fima_compile_options)

# The simulated infrared frame's cost beside the detector's on the same frame (Google Benchmark):
# what the evaluation's run time is made of.
find_package(benchmark REQUIRED)
add_executable(fima_render_bench render_bench.cpp)
target_include_directories(fima_render_bench PRIVATE ${PROJECT_SOURCE_DIR})
target_link_libraries(fima_render_bench PRIVATE fima::eval fima_compile_options benchmark::benchmark)

# What `make bench` builds.
add_custom_target(fima_benchmarks DEPENDS fima_bench fima_pose_bench fima_pipeline_bench fima_server_bench
  fima_read_paths_eval fima_registryless_eval fima_sequence_eval fima_render_bench fima_dm_photos_eval
  fima_eval_frames_bench)

# dm mode against stock ZXing 1.4 on synthetic hard photos of bare Data Matrix symbols and on the
# shared sample folders: reads and wrong reads, not times.
add_executable(fima_dm_photos_eval dm_photos_eval.cpp)
target_include_directories(fima_dm_photos_eval PRIVATE ${PROJECT_SOURCE_DIR})
target_compile_definitions(fima_dm_photos_eval PRIVATE FIMA_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
target_link_libraries(fima_dm_photos_eval PRIVATE fima::core fima_compile_options ZXing::ZXing)
