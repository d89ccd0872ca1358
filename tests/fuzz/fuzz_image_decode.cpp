// libFuzzer target: arbitrary bytes as an image from outside (fima detect's and fima calibrate's
// files, the calibration wizard's upload, a replay folder's frames, a camera's MJPEG frame),
// through fima::decodeImage (the header's size checked, then cv::imdecode) and, for what decodes,
// the detector as fima detect runs it and the board detection of the calibration wizard.
// Beyond the sanitizers' checks (and -rss_limit_mb: a small file must not take gigabytes) it
// aborts when
// - an image decodes larger than the limits, or at another size than its header declared
//   (EXIF may turn it a quarter: width and height swapped);
// - a grey decode is not 8-bit single channel, or bytes without a header it knows decode at all.
#include <cstddef>
#include <cstdint>
#include <cstdlib>
#include <span>

#include <opencv2/core/utility.hpp>
#include <opencv2/imgcodecs.hpp>

#include "core/calib/board.hpp"
#include "core/calib/calibration.hpp"
#include "core/common/image_decode.hpp"
#include "core/detect/detector.hpp"

namespace {

void check(bool ok) {
    if (!ok) std::abort();
}

void checkSize(const cv::Mat& image, const fima::ImageHeader& header, const fima::ImageLimits& limits) {
    check(static_cast<std::int64_t>(image.cols) * image.rows <= limits.max_pixels);
    check(image.cols <= limits.max_side && image.rows <= limits.max_side);
    check((image.cols == header.width && image.rows == header.height) ||
          (image.cols == header.height && image.rows == header.width));
}

} // namespace

extern "C" int LLVMFuzzerInitialize(int* /*argc*/, char*** /*argv*/) {
    cv::setNumThreads(0); // detection on this thread: no pool to leak or race
    return 0;
}

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
    const std::span<const std::uint8_t> bytes(data, size);
    // Smaller than the program's (40 MP): the same checks, and the fuzzer does not spend its time
    // filling large images (the program's limits are the unit tests' business).
    fima::ImageLimits limits;
    limits.max_pixels = std::int64_t{1} << 20;
    limits.max_side = 4096;
    const auto header = fima::readImageHeader(bytes);
    const auto gray = fima::decodeImage(bytes, cv::IMREAD_GRAYSCALE, limits);
    const auto unchanged = fima::decodeImage(bytes, cv::IMREAD_UNCHANGED, limits); // as replay reads
    if (!header) {
        check(!gray && !unchanged); // nothing without a header this reader knows
        return 0;
    }
    if (unchanged) checkSize(*unchanged, *header, limits);
    if (!gray) return 0;
    checkSize(*gray, *header, limits);
    check(gray->type() == CV_8UC1);
    // The detector and the wizard's board detection on what decoded (small ones: the fuzzer
    // looks for decoder bugs, the detector's speed on large frames is the benchmarks' business).
    if (gray->total() <= std::size_t{320} * 240) {
        (void)fima::detect::detect(*gray);
        static const auto board = fima::calib::makeCharucoBoard({});
        check(board.ok());
        (void)fima::calib::detectBoard(*gray, *board);
    }
    return 0;
}
