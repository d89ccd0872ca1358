// Images from outside (an upload, a file, a camera's JPEG frame) decoded with OpenCV behind a size
// check: the width and height the header declares are read first, and an image larger than the
// limit is refused before OpenCV allocates anything. OpenCV's own limit (2^30 pixels) lets a
// 236-byte JPEG that declares 32000 x 32000 pixels take 1 GB and half a minute to "decode".
// Formats: PNG, JPEG, BMP, PNM (PBM/PGM/PPM/PAM), TIFF and WebP; anything else is refused.
// Thread-safety: pure functions; reentrant.
#pragma once

#include <cstdint>
#include <optional>
#include <span>
#include <string>

#include <opencv2/core.hpp>

#include "core/common/expected.hpp"

namespace fima {

struct ImageLimits {
    std::int64_t max_pixels = 40'000'000; // width x height (a 40 MP grey image is 40 MB)
    int max_side = 16384;                 // width and height each
};

struct ImageHeader {
    const char* format = ""; // "PNG", "JPEG", ...
    int width = 0;
    int height = 0;
};

// The format and the size declared by `bytes`' header. Errors: not one of the formats above, or
// a header that is cut short or declares a size of 0.
[[nodiscard]] Expected<ImageHeader> readImageHeader(std::span<const std::uint8_t> bytes);

// The header checked against `limits`, then cv::imdecode with `flags` (cv::IMREAD_*). Errors
// (InvalidArgument): what readImageHeader refuses, a size beyond the limits, or OpenCV not
// decoding it (corrupt); never an exception.
[[nodiscard]] Expected<cv::Mat> decodeImage(std::span<const std::uint8_t> bytes, int flags,
                                            const ImageLimits& limits = {});

// The same for a file (read whole, at most `max_file_bytes`). Errors name the file.
[[nodiscard]] Expected<cv::Mat> readImageFile(const std::string& path, int flags, const ImageLimits& limits = {},
                                              std::size_t max_file_bytes = std::size_t{256} << 20);

} // namespace fima
