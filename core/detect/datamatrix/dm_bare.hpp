// dm mode's reads of bare Data Matrix symbols (no finder box): a candidate outline warped to a
// centred crop and handed to ZXing's own detector, else read by its own clock tracks; and the
// whole frame as the fallback.
// Thread-safety: functions of their arguments; reentrant.
#pragma once

#include <optional>

#include <opencv2/core.hpp>

#include "core/detect/candidates.hpp"
#include "core/detect/detection.hpp"

namespace fima::detect {

// Stage 4c (dm mode): reads a bare Data Matrix in a candidate quad: the quad and a margin for
// its quiet zone are warped to a centred, axis-aligned crop, enlarged where small, and handed to
// ZXing's own detector (which scans the centre lines of what it is given).
[[nodiscard]] std::optional<DataMatrixDetection> decodeBareDataMatrix(const ImagePyramid& pyramid, const Quad& quad);

// The whole frame to ZXing, enlarged and padded with white when it is small (a symbol filling a
// tiny image has no room for ZXing's detector): the fallback of dm mode.
[[nodiscard]] std::optional<DataMatrixDetection> decodeWholeFrameDataMatrix(const cv::Mat& gray);

} // namespace fima::detect
