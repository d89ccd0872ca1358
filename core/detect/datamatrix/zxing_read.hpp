// ZXing-cpp on an 8-bit grey image, for the Data Matrix decoders' .cpp files only (ZXing's headers
// stay out of the detector's interface).
// Thread-safety: a function of its arguments; reentrant.
#pragma once

#include <ZXing/ReadBarcode.h>

#include <exception>

#include <opencv2/core.hpp>

namespace fima::detect {

// ZXing on an 8-bit grey image. ZXing 1.4's Data Matrix detector throws std::out_of_range on some
// sampled grids (an index past its BitMatrix in Deflate, seen on a far, noisy frame): that is no
// symbol, not a failure of the frame.
inline ZXing::Result readBarcode(const cv::Mat& img, const ZXing::DecodeHints& hints) {
    try {
        return ZXing::ReadBarcode({img.data, img.cols, img.rows, ZXing::ImageFormat::Lum, static_cast<int>(img.step)},
                                  hints);
    } catch (const std::exception&) { return {}; }
}

} // namespace fima::detect
