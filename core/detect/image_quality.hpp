// How well a frame can be read, measured on the frame alone (docs/pose.md "A degraded image"):
// the grey levels of its bright and dark ends and its sensor noise. A frame whose white is too
// dark, or whose contrast stands too little above its noise, gives no valid pose however the
// detector tries; the server's degraded-image alarm watches these over time.
// Cost: a sample of at most 64 x 36 blocks; about 20 µs for a 1280x720 frame.
// Thread-safety: pure function; reentrant.
#pragma once

#include <opencv2/core.hpp>

namespace fima::detect {

struct ImageQuality {
    double white = 0; // 98th percentile of the grey levels (the paper's white where a print is in view)
    double black = 0; // 2nd percentile
    double noise = 0; // standard deviation of the sensor noise, grey levels (robust: flat regions)
    // (white - black) / noise: how far the contrast stands above the noise (0 when noise is 0).
    [[nodiscard]] double snr() const { return noise > 0 ? (white - black) / noise : 0; }
};

// Of an 8-bit grey image; an empty or non-8-bit image gives zeros.
[[nodiscard]] ImageQuality measureImageQuality(const cv::Mat& gray);

} // namespace fima::detect
