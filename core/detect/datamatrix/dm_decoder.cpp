#include "core/detect/datamatrix/dm_decoder.hpp"

#include "core/detect/datamatrix/dm_sampling.hpp"
#include "core/detect/datamatrix/dm_soft.hpp"
#include "core/detect/datamatrix/zxing_read.hpp"

namespace fima::detect {

const std::string& decodeModules(const SampledSymbol& symbol, DecodeScratch& ws) {
    if (const std::string* known = ws.cache.find(symbol)) return *known;
    const int n = symbol.size, px = 3, quiet = 2;
    const int side = (n + 2 * quiet) * px;
    // A view of a buffer that only grows (symbol sizes differ from candidate to candidate).
    if (ws.zxing_image.rows < side) ws.zxing_image.create(side, side, CV_8UC1);
    cv::Mat img = ws.zxing_image(cv::Rect(0, 0, side, side));
    img.setTo(cv::Scalar(255));
    for (int r = 0; r < n; ++r) {
        for (int c = 0; c < n; ++c) {
            if (symbol.modules[static_cast<std::size_t>(r * n + c)] != 0) {
                img(cv::Rect((c + quiet) * px, (r + quiet) * px, px, px)).setTo(0);
            }
        }
    }
    ZXing::DecodeHints hints;
    hints.setFormats(ZXing::BarcodeFormat::DataMatrix);
    hints.setIsPure(true);
    hints.setTryRotate(false);
    const auto result = readBarcode(img, hints);
    return ws.cache.insert(symbol, result.isValid() ? result.text() : std::string());
}

bool decodeBoxedDataMatrix(const ImagePyramid& pyramid, const Quad& box, const DetectorOptions& options,
                           DecodeScratch& ws, DataMatrixDetection& out) {
    sampleBoxedSymbol(pyramid, box, options, ws);
    for (std::size_t i = 0; i < ws.symbol_count && i < 2; ++i) {
        const SampledSymbol& sym = ws.symbols[i];
        const std::string& text = decodeModules(sym, ws);
        if (text.empty()) continue;
        out.text.assign(text);
        describeBoxedSymbol(box, sym, out);
        return true;
    }
    if (!options.read_dm_soft || ws.soft_reads_left == 0) return false;
    if (ws.soft_reads_left > 0) --ws.soft_reads_left;
    ++ws.soft_reads;
    const std::string& text = readSoftBoxedSymbol(pyramid.levels.front(), box, options, ws, ws.soft.read);
    if (text.empty()) return false;
    out.text.assign(text);
    describeBoxedSymbol(box, ws.soft.read, out);
    return true;
}

} // namespace fima::detect
