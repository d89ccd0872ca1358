// libFuzzer target: bytes as what a camera shows inside a Data Matrix finder box, through the boxed
// Data Matrix read (core/detect/datamatrix/dm_decoder.hpp: the hard sampler, then the soft re-read
// of dm_soft.hpp with its kernel fit, equalisation, alignment and Reed-Solomon erasures).
// Input: byte 0 picks the module size in px (1.5-5), byte 1 the box's sub-pixel offset and a
// perspective pull of one corner, byte 2 the blur; the rest are the grey levels of the modules of
// a 26x26 grid (row-major, repeated to fill it) inside a black band and a white quiet zone, so
// that the finder checks pass often and the soft path runs on arbitrary module levels.
// Beyond the sanitizers' checks it aborts when
// - a read with a fresh scratch and one with a scratch used for another box first differ (no state
//   of one box may leak into the next);
// - a read's text is not what the ZXing cache would give again (the same box read twice differs).
#include <cstddef>
#include <cstdint>
#include <cstdlib>
#include <string>

#include <opencv2/imgproc.hpp>

#include "core/detect/datamatrix/dm_decoder.hpp"

namespace {

void check(bool ok) {
    if (!ok) std::abort();
}

struct Box {
    cv::Mat image;
    fima::detect::Quad quad;
};

Box render(const std::uint8_t* data, std::size_t size) {
    constexpr int kGrid = 26, kImage = 200;
    const double module = 1.5 + 3.5 * data[0] / 255.0;
    const double band = (kGrid + 4) * module / 14.0; // a sixteenth of the box: (7/8 side) / (n + 4)
    const double side = 2 * band + (kGrid + 4) * module;
    const double x0 = 8 + (data[1] & 15) / 16.0, y0 = 8 + (data[1] >> 4) / 16.0;
    cv::Mat img(kImage, kImage, CV_8UC1, cv::Scalar(200));
    cv::rectangle(img, cv::Rect(cvRound(x0), cvRound(y0), cvRound(side), cvRound(side)), cv::Scalar(20), cv::FILLED);
    cv::rectangle(img,
                  cv::Rect(cvRound(x0 + band), cvRound(y0 + band), cvRound(side - 2 * band), cvRound(side - 2 * band)),
                  cv::Scalar(210), cv::FILLED);
    const std::size_t cells = size > 3 ? size - 3 : 0;
    for (int r = 0; r < kGrid && cells > 0; ++r) {
        for (int c = 0; c < kGrid; ++c) {
            const std::uint8_t g = data[3 + static_cast<std::size_t>(r * kGrid + c) % cells];
            const double x = x0 + band + (c + 2) * module, y = y0 + band + (r + 2) * module;
            cv::rectangle(img,
                          cv::Rect(cvRound(x), cvRound(y), std::max(1, cvRound(module)), std::max(1, cvRound(module))),
                          cv::Scalar(g), cv::FILLED);
        }
    }
    const double blur = 0.3 + 1.5 * data[2] / 255.0;
    cv::GaussianBlur(img, img, cv::Size(0, 0), blur);
    Box b;
    b.image = img;
    const auto f = [](double v) { return static_cast<float>(v); };
    const double pull = ((data[1] * 7) % 11) / 10.0; // up to one px
    b.quad = {cv::Point2f(f(x0 - 0.5), f(y0 - 0.5)), cv::Point2f(f(x0 + side - 0.5 + pull), f(y0 - 0.5)),
              cv::Point2f(f(x0 + side - 0.5), f(y0 + side - 0.5)), cv::Point2f(f(x0 - 0.5), f(y0 + side - 0.5))};
    return b;
}

std::string read(const Box& b, fima::detect::DecodeScratch& ws) {
    fima::detect::ImagePyramid pyramid;
    pyramid.levels.push_back(b.image);
    fima::detect::DataMatrixDetection dm;
    const fima::detect::DetectorOptions options;
    return fima::detect::decodeBoxedDataMatrix(pyramid, b.quad, options, ws, dm) ? dm.text : std::string("<none>");
}

} // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
    if (size < 4) return 0;
    const Box box = render(data, size);
    fima::detect::DecodeScratch fresh;
    const std::string first = read(box, fresh);
    // The same box after another (the input's bytes turned about): the scratch keeps nothing.
    static fima::detect::DecodeScratch used;
    std::string turned(reinterpret_cast<const char*>(data), size);
    for (auto& ch : turned)
        ch = static_cast<char>(255 - static_cast<unsigned char>(ch));
    (void)read(render(reinterpret_cast<const std::uint8_t*>(turned.data()), turned.size()), used);
    check(read(box, used) == first);
    check(read(box, fresh) == first);
    return 0;
}
