#include "core/detect/datamatrix/dm_bare.hpp"

#include <algorithm>
#include <array>
#include <cmath>
#include <numeric>
#include <string>
#include <vector>

#include <opencv2/imgproc.hpp>

#include "core/detect/datamatrix/zxing_read.hpp"
#include "core/geometry/quad.hpp"

namespace fima::detect {
namespace {

// ZXing (try harder, all rotations) on `img`; the symbol's corners mapped back through `to_frame`.
std::optional<DataMatrixDetection> zxingOn(const cv::Mat& img, const cv::Matx33d& to_frame) {
    ZXing::DecodeHints hints;
    hints.setFormats(ZXing::BarcodeFormat::DataMatrix);
    hints.setTryHarder(true);
    hints.setTryRotate(true);
    const auto r = readBarcode(img, hints);
    if (!r.isValid()) return std::nullopt;
    DataMatrixDetection det;
    det.text = r.text();
    det.bytes.assign(r.bytes().begin(), r.bytes().end());
    det.has_box = false;
    det.finder_score = 1;
    const auto& pos = r.position();
    const std::array<ZXing::PointI, 4> pts{pos.topLeft(), pos.topRight(), pos.bottomRight(), pos.bottomLeft()};
    for (std::size_t i = 0; i < 4; ++i) {
        const cv::Vec3d v = to_frame * cv::Vec3d(pts[i].x, pts[i].y, 1);
        det.box[i] = cv::Point2f(static_cast<float>(v[0] / v[2]), static_cast<float>(v[1] / v[2]));
    }
    return det;
}

// Enlarges a small image (shortest side to at least `min_side` px) and pads it with white.
cv::Mat enlargeAndPad(const cv::Mat& img, int min_side, double& scale, int& pad) {
    scale = std::max(1.0, std::ceil(static_cast<double>(min_side) / std::min(img.cols, img.rows)));
    cv::Mat big;
    if (scale > 1) {
        cv::resize(img, big, {}, scale, scale, cv::INTER_LINEAR);
    } else {
        big = img;
    }
    pad = std::max(8, std::min(big.cols, big.rows) / 10);
    cv::Mat out;
    cv::copyMakeBorder(big, out, pad, pad, pad, pad, cv::BORDER_CONSTANT, cv::Scalar(255));
    return out;
}

} // namespace

namespace {

// Where a binary strip changes value.
std::vector<int> transitions(const std::vector<std::uint8_t>& strip) {
    std::vector<int> at;
    for (std::size_t i = 1; i < strip.size(); ++i) {
        if (strip[i] != strip[i - 1]) at.push_back(static_cast<int>(i));
    }
    return at;
}

// The centre of each of `n` runs between transitions `t` over a strip of `extent` px.
std::vector<int> runCentres(const std::vector<int>& t, int n, int extent) {
    std::vector<int> c;
    for (int k = 0; k < n; ++k) {
        const int a = k == 0 ? 0 : t[static_cast<std::size_t>(k - 1)];
        const int b = k == n - 1 ? extent : t[static_cast<std::size_t>(k)];
        c.push_back((a + b) / 2);
    }
    return c;
}

// The crop binarised (1 = dark) and the bounding box of its largest blob of ink in the middle
// (a bare symbol's L finder and clock tracks connect it into one blob); an empty box if none.
cv::Rect symbolBlob(const cv::Mat& crop, int margin, cv::Mat& bw) {
    cv::threshold(crop, bw, 0, 1, cv::THRESH_BINARY_INV | cv::THRESH_OTSU);
    const cv::Rect middle(margin / 2, margin / 2, crop.cols - margin, crop.rows - margin);
    cv::Mat labels, stats, centroids;
    const int blobs = cv::connectedComponentsWithStats(bw(middle), labels, stats, centroids, 8);
    int biggest = 0;
    for (int k = 1; k < blobs; ++k) {
        if (biggest == 0 || stats.at<int>(k, cv::CC_STAT_AREA) > stats.at<int>(biggest, cv::CC_STAT_AREA)) biggest = k;
    }
    if (biggest == 0) return {};
    const cv::Rect box(stats.at<int>(biggest, cv::CC_STAT_LEFT) + middle.x,
                       stats.at<int>(biggest, cv::CC_STAT_TOP) + middle.y, stats.at<int>(biggest, cv::CC_STAT_WIDTH),
                       stats.at<int>(biggest, cv::CC_STAT_HEIGHT));
    return box.width < 16 || box.height < 16 ? cv::Rect() : box;
}

double darkShare(const cv::Mat& bw, cv::Point a, cv::Point b) {
    cv::LineIterator it(bw, a, b);
    double dark = 0;
    for (int i = 0; i < it.count; ++i, ++it)
        dark += **it;
    return it.count > 0 ? dark / it.count : 0;
}

// Which two adjacent sides of the blob are solid (the L finder), as the first of them in the
// order top, right, bottom, left; -1 when no such pair is.
int solidSidePair(const cv::Mat& bw, const cv::Rect& box) {
    const int x0 = box.x + 2, y0 = box.y + 2, x1 = box.x + box.width - 3, y1 = box.y + box.height - 3;
    const std::array<bool, 4> solid{darkShare(bw, {x0, y0}, {x1, y0}) > 0.9, darkShare(bw, {x1, y0}, {x1, y1}) > 0.9,
                                    darkShare(bw, {x0, y1}, {x1, y1}) > 0.9, darkShare(bw, {x0, y0}, {x0, y1}) > 0.9};
    for (std::size_t k = 0; k < 4; ++k) {
        if (solid[k] && solid[(k + 1) % 4] && !solid[(k + 2) % 4] && !solid[(k + 3) % 4]) return static_cast<int>(k);
    }
    return -1;
}

// Reads an upright bare symbol in the middle of `crop` by its own clock tracks: the alternating
// top row and right column give every column's and row's centre, so a print whose modules are of
// uneven width is sampled right (ZXing's detector assumes a regular grid). `margin`: the crop's
// px around the candidate outline.
std::string decodeByClockTracks(const cv::Mat& crop, int margin) {
    cv::Mat bw;
    const cv::Rect blob = symbolBlob(crop, margin, bw);
    if (blob.empty()) return {};
    const int x0 = blob.x, y0 = blob.y, w = blob.width, h = blob.height;
    const int x1 = x0 + w - 1, y1 = y0 + h - 1;
    auto row = [&](int y) {
        return std::vector<std::uint8_t>(bw.ptr<std::uint8_t>(y) + x0, bw.ptr<std::uint8_t>(y) + x1 + 1);
    };
    auto col = [&](int x) {
        std::vector<std::uint8_t> v;
        for (int y = y0; y <= y1; ++y)
            v.push_back(bw.at<std::uint8_t>(y, x));
        return v;
    };
    auto share = [](const std::vector<std::uint8_t>& v) {
        return std::accumulate(v.begin(), v.end(), 0.0) / static_cast<double>(v.size());
    };
    // Upright: the L finder is the left column and the bottom row.
    if (share(col(x0 + 2)) < 0.9 || share(row(y1 - 2)) < 0.9) return {};
    const auto top = transitions(row(y0 + 2)), right = transitions(col(x1 - 2));
    const int cols = static_cast<int>(top.size()) + 1, rows = static_cast<int>(right.size()) + 1;
    if (cols < 8 || rows < 8 || cols % 2 != 0 || rows % 2 != 0) return {};
    const auto xs = runCentres(top, cols, w), ys = runCentres(right, rows, h);
    const int px = 3, quiet = 2;
    cv::Mat img((rows + 2 * quiet) * px, (cols + 2 * quiet) * px, CV_8UC1, cv::Scalar(255));
    for (int r = 0; r < rows; ++r) {
        for (int c = 0; c < cols; ++c) {
            if (bw.at<std::uint8_t>(y0 + ys[static_cast<std::size_t>(r)], x0 + xs[static_cast<std::size_t>(c)]) != 0) {
                img(cv::Rect((c + quiet) * px, (r + quiet) * px, px, px)).setTo(0);
            }
        }
    }
    ZXing::DecodeHints hints;
    hints.setFormats(ZXing::BarcodeFormat::DataMatrix);
    hints.setIsPure(true);
    const auto result = readBarcode(img, hints);
    return result.isValid() ? result.text() : std::string();
}

} // namespace

std::optional<DataMatrixDetection> decodeBareDataMatrix(const ImagePyramid& pyramid, const Quad& quad) {
    const double side = geometry::quadMeanSide(quad);
    // The symbol fills the middle of the crop; a quarter of its side of margin on every side.
    const int symbol_px = std::clamp(static_cast<int>(std::lround(side)), 120, 480);
    const int margin = symbol_px / 4;
    const int canon = symbol_px + 2 * margin;
    const auto lo = static_cast<float>(margin - 0.5), hi = static_cast<float>(margin + symbol_px - 0.5);
    const std::array<cv::Point2f, 4> dst{cv::Point2f(lo, lo), cv::Point2f(hi, lo), cv::Point2f(hi, hi),
                                         cv::Point2f(lo, hi)};
    const cv::Matx33d to_frame(cv::getPerspectiveTransform(dst.data(), quad.data()));
    cv::Mat crop;
    cv::warpPerspective(pyramid.levels.front(), crop, cv::Mat(to_frame), {canon, canon},
                        cv::INTER_LINEAR | cv::WARP_INVERSE_MAP, cv::BORDER_REPLICATE);
    if (auto d = zxingOn(crop, to_frame)) return d;
    // Not a regular grid for ZXing: read the symbol by its own clock tracks, turned upright
    // (only where the blob shows an L finder: most candidates stop here, cheaply).
    cv::Mat bw;
    const cv::Rect blob = symbolBlob(crop, margin, bw);
    const int pair = blob.empty() ? -1 : solidSidePair(bw, blob);
    if (pair < 0) return std::nullopt;
    // Sides top, right, bottom, left are quad sides 0..3; the L must become the left and bottom
    // sides, which for corners starting at quad[s] are sides s+3 and s+2.
    const int shift = (pair + 2) % 4;
    Quad turned;
    for (std::size_t i = 0; i < 4; ++i)
        turned[i] = quad[(i + static_cast<std::size_t>(shift)) % 4];
    const cv::Matx33d turned_to_frame(cv::getPerspectiveTransform(dst.data(), turned.data()));
    cv::Mat upright;
    cv::warpPerspective(pyramid.levels.front(), upright, cv::Mat(turned_to_frame), {canon, canon},
                        cv::INTER_LINEAR | cv::WARP_INVERSE_MAP, cv::BORDER_REPLICATE);
    std::string text = decodeByClockTracks(upright, margin);
    if (!text.empty()) {
        DataMatrixDetection det;
        det.text = text;
        det.bytes = std::move(text);
        det.has_box = false;
        det.box = turned; // upright: corner 0 is the symbol's top-left
        return det;
    }
    return std::nullopt;
}

std::optional<DataMatrixDetection> decodeWholeFrameDataMatrix(const cv::Mat& gray) {
    if (auto d = zxingOn(gray, cv::Matx33d::eye())) return d;
    if (std::min(gray.cols, gray.rows) >= 240) return std::nullopt;
    double scale = 1;
    int pad = 0;
    const cv::Mat img = enlargeAndPad(gray, 240, scale, pad);
    // Padded, enlarged pixel -> frame pixel (OpenCV centres).
    const double o = (scale - 1) / (2 * scale);
    const cv::Matx33d to_frame(1 / scale, 0, -pad / scale - o, 0, 1 / scale, -pad / scale - o, 0, 0, 1);
    return zxingOn(img, to_frame);
}

} // namespace fima::detect
