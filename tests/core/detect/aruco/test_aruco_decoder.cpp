// core/detect/aruco/aruco_decoder: a tag36h10 marker's cells against the dictionary, whatever
// corner its quad starts at; bits corrected up to the dictionary's capability and no further; no
// marker where there is no contrast. The dictionary's indexed search against its full scan.
#include <gtest/gtest.h>

#include <array>
#include <bit>
#include <random>
#include <vector>

#include <opencv2/imgproc.hpp>

#include "core/detect/aruco/aruco_decoder.hpp"
#include "core/detect/aruco/aruco_dictionary.hpp"
#include "core/marker/tag36h10.hpp"

using namespace fima;

namespace {

constexpr int kPx = 12;     // px per module
constexpr int kMargin = 40; // white around the marker

// The marker `id` drawn upright, with `flips` of its data modules inverted (row-major from the
// first data module).
cv::Mat drawTag(int id, int flips = 0) {
    const marker::ModuleGrid grid = marker::tag36h10Marker(id).value();
    const int n = grid.size();
    cv::Mat img(n * kPx + 2 * kMargin, n * kPx + 2 * kMargin, CV_8UC1, cv::Scalar(230));
    int flipped = 0;
    for (int r = 0; r < n; ++r) {
        for (int c = 0; c < n; ++c) {
            bool black = grid.black(r, c);
            const bool data = r > 0 && c > 0 && r < n - 1 && c < n - 1;
            if (data && flipped < flips && (r * n + c) % 3 == 0) {
                black = !black;
                ++flipped;
            }
            if (black) img(cv::Rect(kMargin + c * kPx, kMargin + r * kPx, kPx, kPx)).setTo(25);
        }
    }
    return img;
}

detect::Quad outline(const cv::Mat& img) {
    const auto lo = static_cast<float>(kMargin - 0.5), hi = static_cast<float>(img.cols - kMargin - 0.5);
    return {cv::Point2f(lo, lo), cv::Point2f(hi, lo), cv::Point2f(hi, hi), cv::Point2f(lo, hi)};
}

std::optional<detect::ArucoDetection> decode(const cv::Mat& img, const detect::Quad& quad) {
    detect::ImagePyramid pyramid;
    detect::buildPyramid(img, 3, pyramid);
    return detect::decodeAruco(pyramid, quad, detect::DetectorOptions{});
}

} // namespace

TEST(ArucoDecoder, ReadsTheIdWithItsTopLeftCornerFirstFromAnyStartingCorner) {
    const cv::Mat img = drawTag(134);
    const detect::Quad quad = outline(img);
    for (int start = 0; start < 4; ++start) {
        detect::Quad turned;
        for (std::size_t i = 0; i < 4; ++i)
            turned[i] = quad[(i + static_cast<std::size_t>(start)) % 4];
        const auto a = decode(img, turned);
        ASSERT_TRUE(a.has_value()) << "start " << start;
        EXPECT_EQ(a->id, 134);
        EXPECT_EQ(a->hamming, 0);
        EXPECT_GE(a->margin_bits, 10); // tag36h10: codes at least 10 bits apart
        EXPECT_NEAR(a->contrast, 205, 10);
        EXPECT_LT(cv::norm(a->corners[0] - quad[0]), 1e-3) << "the marker's own top-left, whatever the quad's";
    }
}

TEST(ArucoDecoder, ARotatedMarkerKeepsItsIdAndItsOwnTopLeft) {
    cv::Mat img;
    cv::rotate(drawTag(479), img, cv::ROTATE_90_CLOCKWISE);
    const auto a = decode(img, outline(img));
    ASSERT_TRUE(a.has_value());
    EXPECT_EQ(a->id, 479);
    // Turned clockwise, the marker's top-left is the image's top-right.
    EXPECT_LT(cv::norm(a->corners[0] - outline(img)[1]), 1e-3);
}

TEST(ArucoDecoder, BitsAreCorrectedUpToTheCapabilityAndNoFurther) {
    for (int flips = 1; flips <= 4; ++flips) {
        const cv::Mat img = drawTag(7, flips);
        const auto a = decode(img, outline(img));
        ASSERT_TRUE(a.has_value()) << flips;
        EXPECT_EQ(a->id, 7);
        EXPECT_EQ(a->hamming, flips);
    }
    const cv::Mat five = drawTag(7, 5);
    const auto a = decode(five, outline(five));
    EXPECT_TRUE(!a.has_value() || a->id != 7) << "5 bits are beyond the correction of a 10-bit distance";
    EXPECT_FALSE(a.has_value() && a->hamming > 4);
}

TEST(ArucoDecoder, NoMarkerWithoutContrast) {
    const cv::Mat grey(200, 200, CV_8UC1, cv::Scalar(128));
    EXPECT_FALSE(decode(grey, outline(grey)).has_value());
}

// The full scan answers as a brute force does, and the chunk index as the full scan: a word
// within the distance gets match()'s answer (the same id, rotation and next-nearest distance),
// any other word nothing; for words at every distance from a code, in every rotation, and for
// random words.
TEST(ArucoDictionary, MatchWithinAnswersAsTheFullScan) {
    std::mt19937_64 rng(5);
    for (const std::string name : {"tag36h10", "DICT_4X4_50", "DICT_6X6_250", "tag36h11"}) {
        const auto dict = detect::ArucoDictionary::byName(name).value();
        const int words_bits = dict->bits() * dict->bits();
        const int correctable = (dict->minDistance() - 1) / 2;
        std::vector<std::array<std::uint64_t, 4>> rotations(static_cast<std::size_t>(dict->size()));
        for (int id = 0; id < dict->size(); ++id) {
            auto& r = rotations[static_cast<std::size_t>(id)];
            r[0] = dict->code(id);
            for (std::size_t k = 1; k < 4; ++k)
                r[k] = detect::rotateBitsClockwise(r[k - 1], dict->bits());
        }
        int near = 0;
        for (int trial = 0; trial < 1500; ++trial) {
            std::uint64_t word = 0;
            if (trial % 4 == 3) {
                word = rng() & ((std::uint64_t{1} << words_bits) - 1);
            } else {
                const auto id = static_cast<int>(rng() % static_cast<std::uint64_t>(dict->size()));
                word = dict->code(id);
                for (int k = static_cast<int>(rng() % 4); k > 0; --k)
                    word = detect::rotateBitsClockwise(word, dict->bits());
                for (int flips = static_cast<int>(rng() % static_cast<std::uint64_t>(correctable + 3)); flips > 0;
                     --flips)
                    word ^= std::uint64_t{1} << (rng() % static_cast<std::uint64_t>(words_bits));
            }
            // The full scan against a brute force written here: the nearest code (the first
            // rotation at its distance), and the nearest other code.
            const detect::ArucoMatch full = dict->match(word);
            int best = words_bits + 1, next = words_bits + 1, best_id = -1, best_rot = 0;
            for (int id = 0; id < dict->size(); ++id) {
                int least = words_bits + 1, rot = 0;
                for (int k = 0; k < 4; ++k) {
                    const int d =
                        std::popcount(word ^ rotations[static_cast<std::size_t>(id)][static_cast<std::size_t>(k)]);
                    if (d < least) {
                        least = d;
                        rot = k;
                    }
                }
                if (least < best) {
                    next = best;
                    best = least;
                    best_id = id;
                    best_rot = rot;
                } else if (least < next) {
                    next = least;
                }
            }
            ASSERT_EQ(full.id, best_id) << name << " word " << word;
            ASSERT_EQ(full.rotation, best_rot) << name << " word " << word;
            ASSERT_EQ(full.hamming, best);
            ASSERT_EQ(full.next_hamming, next);
            for (int within = 0; within <= correctable + 1; ++within) {
                const auto got = dict->matchWithin(word, within);
                ASSERT_EQ(got.has_value(), full.hamming <= within) << name << " word " << word << " within " << within;
                if (!got) continue;
                ++near;
                EXPECT_EQ(got->id, full.id);
                EXPECT_EQ(got->rotation, full.rotation);
                EXPECT_EQ(got->hamming, full.hamming);
                EXPECT_EQ(got->next_hamming, full.next_hamming);
            }
        }
        EXPECT_GT(near, 800) << name;
    }
}
