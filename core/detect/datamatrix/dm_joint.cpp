#include "core/detect/datamatrix/dm_joint.hpp"

#include <vector>

#include "core/detect/dah/dah_layout.hpp"
#include "core/detect/datamatrix/dm_codewords.hpp"
#include "core/detect/datamatrix/dm_decoder.hpp"
#include "core/detect/datamatrix/dm_sampling.hpp"
#include "core/geometry/quad.hpp"
#include "core/geometry/warp.hpp"
#include "core/marker/datamatrix_writer.hpp"
#include "core/marker/marker.hpp"

namespace fima::detect {
namespace {

// The other symbol encoded afresh agrees with its samples in at least a quarter of its error
// correction codewords (which differ completely between payloads that differ in one character).
bool otherAgrees(const std::string& text, int size, int data_codewords, const std::vector<std::uint8_t>& sampled) {
    auto expected = marker::encodeDataMatrix(text, size);
    if (!expected || expected->modules.size() != size) return false;
    std::vector<std::uint8_t> cw;
    if (!readDmCodewords(expected->modules, cw) || cw.size() != sampled.size()) return false;
    std::size_t same = 0;
    for (auto i = static_cast<std::size_t>(data_codewords); i < cw.size(); ++i)
        same += cw[i] == sampled[i] ? 1 : 0;
    return 4 * same >= cw.size() - static_cast<std::size_t>(data_codewords);
}

} // namespace

std::optional<JointDmRead> readDataMatrixPair(const SampledSymbol& top_left, const SampledSymbol& bottom_right,
                                              DecodeScratch& ws) {
    const int n = top_left.size;
    if (n != bottom_right.size) return std::nullopt;
    const auto layout = dmSquareLayout(n);
    if (!layout || layout->blocks != 1) return std::nullopt;
    std::vector<std::uint8_t> a, b;
    if (!readDmCodewords(top_left.modules, n, a) || !readDmCodewords(bottom_right.modules, n, b)) return std::nullopt;
    std::vector<int> erasures;
    for (int i = 0; i < layout->data_codewords; ++i)
        if (a[static_cast<std::size_t>(i)] != b[static_cast<std::size_t>(i)]) erasures.push_back(i);
    if (static_cast<int>(erasures.size()) > layout->error_codewords - kDmSpareCodewords) return std::nullopt;

    struct Side {
        const std::vector<std::uint8_t>* codewords;
        char prefix;
        const std::vector<std::uint8_t>* other;
        char other_prefix;
        bool top_left;
    };
    for (const Side& side : {Side{&a, '%', &b, '&', true}, Side{&b, '&', &a, '%', false}}) {
        std::vector<std::uint8_t> work = *side.codewords;
        const auto fixed = correctDmCodewords(work, *layout, erasures, kDmSpareCodewords);
        if (!fixed) continue;
        SampledSymbol corrected;
        corrected.size = n;
        if (!writeDmCodewords(work, n, corrected.modules)) continue;
        const std::string text = decodeModules(corrected, ws);
        if (text.size() < 2 || text.front() != side.prefix) continue;
        std::string payload = text.substr(1);
        if (!marker::validatePayload(payload)) continue;
        if (!otherAgrees(std::string(1, side.other_prefix) + payload, n, layout->data_codewords, *side.other)) continue;
        JointDmRead r;
        r.payload = std::move(payload);
        r.from_top_left = side.top_left;
        r.erasures = fixed->erasures;
        r.errors = fixed->errors;
        return r;
    }
    return std::nullopt;
}

namespace {

cv::Point2f mapped(const cv::Matx33d& h, const cv::Point2f& p) {
    const cv::Vec3d v = h * cv::Vec3d(p.x, p.y, 1.0);
    return {static_cast<float>(v[0] / v[2]), static_cast<float>(v[1] / v[2])};
}

// Does `br` (oriented) lie where the layout puts the bottom-right cell, given `tl` (oriented)?
bool diagonalCells(const Corners& tl, const Corners& br) {
    const cv::Matx33d h = geometry::perspectiveTransform(dahCellCorners(DahCell::TopLeft), tl);
    const auto want = dahCellCorners(DahCell::BottomRight);
    const double tolerance = 0.12 * geometry::quadMeanSide(tl);
    for (std::size_t i = 0; i < 4; ++i)
        if (cv::norm(mapped(h, want[i]) - br[i]) > tolerance) return false;
    return true;
}

void appendJoint(std::vector<DataMatrixDetection>& out, const SampledSymbol& sym, const Quad& box, char prefix,
                 const std::string& payload) {
    DataMatrixDetection d;
    d.text = std::string(1, prefix) + payload;
    describeBoxedSymbol(box, sym, d);
    d.joint = true;
    out.push_back(std::move(d));
}

} // namespace

void readFailedBoxPairs(const std::vector<FailedBox>& boxes, std::size_t count, DecodeScratch& ws,
                        std::vector<DataMatrixDetection>& out) {
    count = std::min(count, boxes.size());
    for (std::size_t i = 0; i < count; ++i) {
        for (std::size_t j = 0; j < count; ++j) {
            if (i == j) continue;
            const FailedBox& tl = boxes[i];
            const FailedBox& br = boxes[j];
            for (std::size_t si = 0; si < tl.symbol_count; ++si) {
                for (std::size_t sj = 0; sj < br.symbol_count; ++sj) {
                    const SampledSymbol& a = tl.symbols[si];
                    const SampledSymbol& b = br.symbols[sj];
                    if (a.size != b.size || !diagonalCells(orientedBox(tl.box, a), orientedBox(br.box, b))) continue;
                    if (const auto r = readDataMatrixPair(a, b, ws)) {
                        appendJoint(out, a, tl.box, '%', r->payload);
                        appendJoint(out, b, br.box, '&', r->payload);
                        return; // one pair per frame is what a docking view holds; the rest stay unread
                    }
                }
            }
        }
    }
}

} // namespace fima::detect
