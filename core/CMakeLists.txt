# fima::core: value in, value out. The marker spec and generator now; the detector stages,
# pose and the scene renderer join it (../shared/ARCHITECTURE.md).
add_library(fima_core
  calib/board.cpp
  calib/calibration.cpp
  common/bounded_json.cpp
  common/csv.cpp
  common/heap.cpp
  common/image_decode.cpp
  common/length.cpp
  common/log_text.cpp
  common/xml_text.cpp
  detect/aruco/aruco_decoder.cpp
  detect/aruco/aruco_dictionary.cpp
  detect/candidates.cpp
  detect/canonical.cpp
  detect/contours.cpp
  detect/dah/guided_search.cpp
  detect/dah/marker_registry.cpp
  detect/dah/pattern_combiner.cpp
  detect/datamatrix/dm_bare.cpp
  detect/datamatrix/dm_clock_grid.cpp
  detect/datamatrix/dm_codewords.cpp
  detect/datamatrix/dm_decoder.cpp
  detect/datamatrix/dm_joint.cpp
  detect/datamatrix/dm_registry.cpp
  detect/datamatrix/dm_sampling.cpp
  detect/datamatrix/dm_soft.cpp
  detect/datamatrix/dm_symbol.cpp
  detect/detection_json.cpp
  detect/detector.cpp
  detect/image_quality.cpp
  geometry/line_fit.cpp
  geometry/polygon.cpp
  geometry/warp.cpp
  marker/datamatrix_writer.cpp
  marker/marker.cpp
  marker/marker_ids.cpp
  marker/marker_layout.cpp
  marker/marker_readback.cpp
  marker/marker_render.cpp
  marker/print_page.cpp
  marker/tag36h10.cpp
  pose/docking.cpp
  pose/pattern_points.cpp
  pose/pose_json.cpp
  pose/pose.cpp
  pose/projection.cpp
  pose/pose_tracker.cpp
  pose/pattern_tracks.cpp
  pose/pose_stage.cpp
  sim/scene.cpp
)
add_library(fima::core ALIAS fima_core)
# The detector's pixel loops (pyramid, threshold, border following) at -O3 where the build
# optimises: GCC's -O2 vectorises a loop only where its count is a known multiple of the vector
# width (docs/detector.md, "Speed").
set_source_files_properties(detect/candidates.cpp detect/contours.cpp
  PROPERTIES COMPILE_OPTIONS "$<$<CONFIG:Release,RelWithDebInfo>:-O3>")
target_include_directories(fima_core PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(fima_core
  PUBLIC opencv_core opencv_imgproc opencv_calib3d opencv_aruco nlohmann_json::nlohmann_json
  PRIVATE fima_compile_options opencv_imgcodecs ZXing::ZXing ZLIB::ZLIB PkgConfig::CAIRO PkgConfig::DMTX Fec::fec)
