// The soft re-read of a boxed Data Matrix (core/detect/datamatrix/dm_soft.hpp): far, blurred
// symbols whose hard-sampled grid does not decode are read once their blur is measured and
// undone; damaged ones once their least reliable codewords become erasures; and grids that are
// no symbol (valid finder patterns around random codewords) never decode.
#include <gtest/gtest.h>

#include <cstdio>
#include <random>
#include <string>
#include <vector>

#include <opencv2/imgproc.hpp>

#include "core/detect/datamatrix/dm_codewords.hpp"
#include "core/detect/datamatrix/dm_decoder.hpp"
#include "core/detect/datamatrix/dm_sampling.hpp"
#include "core/detect/datamatrix/dm_soft.hpp"
#include "core/detect/detector.hpp"
#include "core/marker/datamatrix_writer.hpp"
#include "core/marker/marker.hpp"

using namespace fima;

namespace {

// Upright modules (row-major, 1 = black) of `text`'s smallest square symbol.
std::vector<std::uint8_t> modulesOf(const std::string& text, int& n) {
    const auto s = marker::encodeDataMatrix(text).value();
    n = s.modules.size();
    std::vector<std::uint8_t> m;
    for (int r = 0; r < n; ++r)
        for (int c = 0; c < n; ++c)
            m.push_back(s.modules.black(r, c) ? 1 : 0);
    return m;
}

struct BoxedImage {
    cv::Mat image;
    detect::Quad box;
};

// A finder box of outer side `side` px in the DAH's proportions (band 1/16 of the side, two
// white modules around the symbol), at a sub-pixel offset, rendered at 8x and reduced (each
// pixel the mean of what it sees), then blurred (Gaussian, `blur` px) with noise (`noise` grey).
BoxedImage renderBoxed(const std::vector<std::uint8_t>& modules, int n, double side, double blur, double noise,
                       std::mt19937& rng) {
    constexpr int kScale = 8, kSize = 128;
    std::uniform_real_distribution<double> u(0, 1);
    const double x0 = 30 + u(rng), y0 = 30 + u(rng);
    cv::Mat big(kSize * kScale, kSize * kScale, CV_8UC1, cv::Scalar(210));
    auto rect = [&](double x, double y, double w, double h, int grey) {
        cv::rectangle(big, cv::Point(cvRound(x * kScale), cvRound(y * kScale)),
                      cv::Point(cvRound((x + w) * kScale) - 1, cvRound((y + h) * kScale) - 1), cv::Scalar(grey),
                      cv::FILLED);
    };
    const double band = side / 16, inner = side - 2 * band, m = inner / (n + 4);
    rect(x0, y0, side, side, 25);
    rect(x0 + band, y0 + band, inner, inner, 210);
    for (int r = 0; r < n; ++r)
        for (int c = 0; c < n; ++c)
            if (modules[static_cast<std::size_t>(r * n + c)] != 0)
                rect(x0 + band + (c + 2) * m, y0 + band + (r + 2) * m, m, m, 25);
    BoxedImage out;
    cv::resize(big, out.image, cv::Size(kSize, kSize), 0, 0, cv::INTER_AREA);
    cv::Mat f;
    out.image.convertTo(f, CV_32F);
    cv::GaussianBlur(f, f, cv::Size(0, 0), blur);
    cv::Mat grain(f.size(), CV_32F);
    cv::randn(grain, 0, noise);
    f += grain;
    f.convertTo(out.image, CV_8U);
    // The box's outer edge at x0 in the 8x image is at x0 - 1/2 in the reduced image's pixel
    // coordinates (OpenCV's: a pixel's centre at its index).
    const auto e0 = static_cast<float>(x0 - 0.5), f0 = static_cast<float>(y0 - 0.5), s = static_cast<float>(side);
    out.box = {cv::Point2f(e0, f0), cv::Point2f(e0 + s, f0), cv::Point2f(e0 + s, f0 + s), cv::Point2f(e0, f0 + s)};
    return out;
}

struct Reads {
    int hard = 0, soft = 0, wrong = 0;
};

// The modules of an n x n symbol holding random codewords (no Reed-Solomon codeword) inside valid
// finder patterns; empty for a bad size.
std::vector<std::uint8_t> randomCodewordModules(int n, std::mt19937& rng) {
    const auto layout = detect::dmSquareLayout(n);
    if (!layout) return {};
    std::vector<std::uint8_t> cw(static_cast<std::size_t>(layout->data_codewords + layout->error_codewords));
    for (auto& c : cw)
        c = static_cast<std::uint8_t>(rng());
    std::vector<std::uint8_t> modules;
    if (!detect::writeDmCodewords(cw, n, modules)) return {};
    return modules;
}

// Reads `trials` renderings of `text` with the hard sampler alone and with the soft re-read.
Reads readRenderings(const std::string& text, double side, double blur, double noise, int trials) {
    int n = 0;
    const auto modules = modulesOf(text, n);
    std::mt19937 rng(7);
    detect::DecodeScratch ws;
    detect::DataMatrixDetection dm;
    detect::DetectorOptions hard, soft;
    hard.read_dm_soft = false;
    Reads reads;
    for (int t = 0; t < trials; ++t) {
        cv::theRNG().state = static_cast<std::uint64_t>(t + 1);
        const BoxedImage b = renderBoxed(modules, n, side, blur, noise, rng);
        detect::ImagePyramid pyramid;
        pyramid.levels.push_back(b.image);
        if (detect::decodeBoxedDataMatrix(pyramid, b.box, hard, ws, dm)) {
            ++reads.hard;
            reads.wrong += dm.text != text ? 1 : 0;
        }
        if (detect::decodeBoxedDataMatrix(pyramid, b.box, soft, ws, dm)) {
            ++reads.soft;
            reads.wrong += dm.text != text ? 1 : 0;
        }
    }
    return reads;
}

} // namespace

// A DAH symbol of 18x18 modules in a 56 px box (what a 50 mm print is at 250 mm): modules of
// 2.2 px. Under a defocus of 1.2 px the hard sampler reads few; the soft re-read reads nearly all.
TEST(DmSoft, ReadsFarBlurredSymbolsTheHardSamplerCannot) {
    const Reads r = readRenderings("%ASSEMBLY-3/ST-042", 56, 1.2, 2.5, 40);
    EXPECT_EQ(r.wrong, 0);
    EXPECT_GE(r.soft, 36) << "hard " << r.hard;
    EXPECT_GE(r.soft, r.hard + 15);
}

// Sharp and near: the soft path changes nothing that reads already (the hard sampler reads first).
TEST(DmSoft, SharpSymbolsStillRead) {
    const Reads r = readRenderings("%LINE3/ST-042", 90, 0.5, 2, 10);
    EXPECT_EQ(r.hard, 10);
    EXPECT_EQ(r.soft, 10);
    EXPECT_EQ(r.wrong, 0);
}

// The equalised levels of a blurred symbol: its modules as printed, where a threshold at the
// module centres gets many wrong.
TEST(DmSoft, EqualisationRecoversTheModules) {
    int n = 0;
    const auto modules = modulesOf("%Kühl-Öl/Docks", n);
    std::mt19937 rng(3);
    cv::theRNG().state = 11;
    const BoxedImage b = renderBoxed(modules, n, 56, 1.3, 1.5, rng);
    detect::ImagePyramid pyramid;
    pyramid.levels.push_back(b.image);
    detect::DecodeScratch ws;
    detect::DetectorOptions options;
    detect::sampleBoxedSymbol(pyramid, b.box, options, ws);
    const detect::SampledSymbol* found = nullptr; // the true size among the two best
    for (std::size_t i = 0; i < ws.symbol_count; ++i)
        if (ws.symbols[i].size == n && ws.symbols[i].rotation == 0) found = &ws.symbols[i];
    ASSERT_NE(found, nullptr);
    const detect::SampledSymbol sym = *found;
    detect::SoftLevels levels;
    ASSERT_TRUE(detect::equaliseBoxedSymbol(b.image, b.box, sym, ws, levels));
    int hard_wrong = 0, soft_wrong = 0;
    for (std::size_t i = 0; i < modules.size(); ++i) {
        hard_wrong += sym.modules[i] != modules[i] ? 1 : 0;
        soft_wrong += (levels.level[i] > 0.5F ? 1 : 0) != modules[i] ? 1 : 0;
    }
    std::printf("modules wrong of %zu: %d hard, %d equalised (kernel centre %.2f)\n", modules.size(), hard_wrong,
                soft_wrong, levels.kernel_centre);
    EXPECT_LE(soft_wrong, 2) << "hard " << hard_wrong;
    EXPECT_GE(hard_wrong, 3 * soft_wrong + 10);
    EXPECT_LT(levels.kernel_centre, 0.6); // the blur was measured
}

// A band of grey over a third of the symbol: more codewords lost than errors-only decoding
// corrects, read once the least reliable ones are erasures.
TEST(DmSoft, ErasuresReadADamagedSymbol) {
    int n = 0;
    const std::string text = "%DAH-pattern";
    const auto modules = modulesOf(text, n);
    std::mt19937 rng(5);
    int hard = 0, soft = 0;
    for (int t = 0; t < 10; ++t) {
        cv::theRNG().state = static_cast<std::uint64_t>(t + 100);
        BoxedImage b = renderBoxed(modules, n, 90, 0.6, 2, rng);
        const double top = b.box[0].y + 90 * (0.1 + 0.03 * t), height = 90 * 0.16;
        cv::rectangle(b.image, cv::Point(cvRound(b.box[0].x + 15), cvRound(top)),
                      cv::Point(cvRound(b.box[0].x + 75), cvRound(top + height)), cv::Scalar(120), cv::FILLED);
        detect::ImagePyramid pyramid;
        pyramid.levels.push_back(b.image);
        detect::DecodeScratch ws;
        detect::DataMatrixDetection dm;
        detect::DetectorOptions options;
        options.read_dm_soft = false;
        hard += detect::decodeBoxedDataMatrix(pyramid, b.box, options, ws, dm) ? 1 : 0;
        options.read_dm_soft = true;
        if (detect::decodeBoxedDataMatrix(pyramid, b.box, options, ws, dm)) {
            EXPECT_EQ(dm.text, text);
            ++soft;
        }
    }
    EXPECT_GE(soft, 8) << "hard " << hard;
    EXPECT_GE(soft, hard + 4);
}

// Valid finder patterns around random codewords (no Reed-Solomon codeword): sampled, equalised
// and given every erasure count, none decodes.
TEST(DmSoft, RandomCodewordsNeverDecode) {
    std::mt19937 rng(2026);
    detect::DecodeScratch ws;
    detect::DataMatrixDetection dm;
    const detect::DetectorOptions options;
    int sampled = 0, decoded = 0;
    for (int t = 0; t < 300; ++t) {
        const int n = t % 3 == 0 ? 12 : (t % 3 == 1 ? 16 : 18);
        const auto modules = randomCodewordModules(n, rng);
        ASSERT_FALSE(modules.empty());
        cv::theRNG().state = static_cast<std::uint64_t>(t + 1);
        const BoxedImage b = renderBoxed(modules, n, 40.0 + t % 50, 0.5 + 0.003 * t, 2.5, rng);
        detect::ImagePyramid pyramid;
        pyramid.levels.push_back(b.image);
        detect::sampleBoxedSymbol(pyramid, b.box, options, ws);
        sampled += ws.symbol_count > 0 ? 1 : 0;
        decoded += detect::decodeBoxedDataMatrix(pyramid, b.box, options, ws, dm) ? 1 : 0;
    }
    EXPECT_GE(sampled, 250); // the finder patterns passed: the soft path was tried
    EXPECT_EQ(decoded, 0);
}

// A frame of twenty finder boxes around random codewords (a sheet of failed prints, or a hostile
// scene): the detector re-reads at most kSoftReadsPerFrame of them softly, and reads none.
TEST(DmSoft, AFrameOfManyFailingBoxesReReadsAtMostABudget) {
    std::mt19937 rng(99);
    cv::Mat frame(4 * 128, 5 * 128, CV_8UC1, cv::Scalar(210));
    for (int t = 0; t < 20; ++t) {
        const int n = 18;
        const auto modules = randomCodewordModules(n, rng);
        ASSERT_FALSE(modules.empty());
        cv::theRNG().state = static_cast<std::uint64_t>(t + 1);
        const BoxedImage b = renderBoxed(modules, n, 64, 0.8, 2, rng);
        b.image.copyTo(frame(cv::Rect((t % 5) * 128, (t / 5) * 128, 128, 128)));
    }
    detect::DetectorOptions options;
    options.mode = detect::DetectMode::DataMatrixBox;
    const auto result = detect::detect(frame, options);
    EXPECT_TRUE(result.data_matrices.empty());
    EXPECT_EQ(result.soft_reads, detect::kSoftReadsPerFrame) << result.candidates_dm << " boxes found";
}

// The sampled grid's index of an upright module: `rotation` clockwise turns undone one at a
// time (upright (r, c) came from (n-1-c, r)) give the same module as the closed form.
TEST(DmSampling, ModuleIndexUndoesEachTurn) {
    for (const int n : {10, 12, 18, 25}) {
        for (int rotation = 0; rotation < 4; ++rotation) {
            for (int r = 0; r < n; ++r) {
                for (int c = 0; c < n; ++c) {
                    int sr = r, sc = c;
                    for (int k = 0; k < rotation; ++k) {
                        const int pr = n - 1 - sc, pc = sr;
                        sr = pr;
                        sc = pc;
                    }
                    ASSERT_EQ(detect::sampledModuleIndex(r, c, n, rotation), static_cast<std::size_t>(sr * n + sc))
                        << n << " " << rotation << " " << r << " " << c;
                }
            }
        }
    }
}
