// The detector on real third-party images (../shared/data): OpenCV's ArUco tutorial photos,
// AprilRobotics' canonical tag36h10 images, and zxing-cpp's photos without any code.
#include <gtest/gtest.h>

#include <fstream>
#include <map>
#include <sstream>
#include <utility>
#include <vector>

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "core/detect/detector.hpp"
#include "tests/support/test_data.hpp"

using namespace fima;
namespace fs = std::filesystem;

namespace {

struct TruthMarker {
    int id;
    std::array<cv::Point2d, 4> corners;
};

std::vector<TruthMarker> readTruth(const fs::path& file) {
    std::ifstream in(file);
    std::vector<TruthMarker> out;
    std::string line;
    while (std::getline(in, line)) {
        if (line.empty() || line[0] == '#') continue;
        std::istringstream s(line);
        TruthMarker t{};
        s >> t.id;
        for (auto& c : t.corners)
            s >> c.x >> c.y;
        out.push_back(t);
    }
    return out;
}

detect::DetectorOptions arucoOptions(const std::string& dict) {
    detect::DetectorOptions o;
    o.mode = detect::DetectMode::Aruco;
    o.dictionary = detect::ArucoDictionary::byName(dict).value();
    return o;
}

} // namespace

// Every marker of the photo with its id and its corners where OpenCV's gold values put them; no
// id that is not there.
class OpenCvTutorialPhoto : public ::testing::TestWithParam<const char*> {};

TEST_P(OpenCvTutorialPhoto, IdsAndCornersMatchGold) {
    FIMA_REQUIRE_SHARED_DATA(data);
    const fs::path dir = data / "realworld" / "aruco" / "opencv-tutorial";
    const std::string stem = GetParam();
    const cv::Mat gray = cv::imread((dir / (stem + ".jpg")).string(), cv::IMREAD_GRAYSCALE);
    ASSERT_FALSE(gray.empty());
    const auto truth = readTruth(dir / (stem + ".gt.txt"));
    ASSERT_FALSE(truth.empty());
    auto options = arucoOptions("DICT_6X6_250");
    options.min_marker_side_px = 16;
    const auto result = detect::detect(gray, options);
    for (const auto& t : truth) {
        const detect::ArucoDetection* found = nullptr;
        for (const auto& a : result.arucos) {
            if (a.id == t.id) found = &a;
        }
        ASSERT_NE(found, nullptr) << "id " << t.id << " not found";
        // The gold values are integers from OpenCV's unrefined detector: contour pixels, about
        // half a pixel inside the true edge that FiMa's refinement finds, then rounded. So each
        // corner is held to 1.5 px, and the marker's centre (where that outward bias cancels; the rounding
        // of the four gold corners alone moves it up to 0.7 px) to
        // 0.75 px.
        cv::Point2d centre_found(0, 0), centre_truth(0, 0);
        for (std::size_t k = 0; k < 4; ++k) {
            EXPECT_LE(cv::norm(cv::Point2d(found->corners[k]) - t.corners[k]), 1.5) << "id " << t.id << " corner " << k;
            centre_found += cv::Point2d(found->corners[k]) * 0.25;
            centre_truth += t.corners[k] * 0.25;
        }
        EXPECT_LE(cv::norm(centre_found - centre_truth), 0.75) << "id " << t.id;
    }
    for (const auto& a : result.arucos) {
        EXPECT_TRUE(std::any_of(truth.begin(), truth.end(), [&](const TruthMarker& t) { return t.id == a.id; }))
            << "wrong id " << a.id;
    }
}
INSTANTIATE_TEST_SUITE_P(Photos, OpenCvTutorialPhoto, ::testing::Values("singlemarkersoriginal", "choriginal"));

TEST(OpenCvTutorialPhoto, DiamondsWithACustomDictionaryFile) {
    FIMA_REQUIRE_SHARED_DATA(data);
    const fs::path dir = data / "realworld" / "aruco" / "opencv-tutorial";
    const cv::Mat gray = cv::imread((dir / "diamondmarkers.png").string(), cv::IMREAD_GRAYSCALE);
    ASSERT_FALSE(gray.empty());
    auto options = arucoOptions((dir / "tutorial_dict.yml").string());
    options.min_marker_side_px = 16;
    const auto result = detect::detect(gray, options);
    std::vector<int> ids, want;
    for (const auto& a : result.arucos)
        ids.push_back(a.id);
    for (const auto& t : readTruth(dir / "diamondmarkers.gt.txt"))
        want.push_back(t.id);
    std::sort(ids.begin(), ids.end());
    std::sort(want.begin(), want.end());
    EXPECT_EQ(ids, want);
}

// Every canonical AprilRobotics image decodes to its own id with FiMa's tag36h10, corner 0 at
// the image's top-left.
TEST(CanonicalTag36h10, EveryIdDecodes) {
    FIMA_REQUIRE_SHARED_DATA(data);
    const fs::path dir = data / "reference" / "tag36h10";
    const auto options = arucoOptions("tag36h10");
    int checked = 0;
    for (int id = 0; id < 2320; ++id) {
        char name[32];
        std::snprintf(name, sizeof name, "tag36_10_%05d.png", id);
        cv::Mat img = cv::imread((dir / name).string(), cv::IMREAD_GRAYSCALE);
        ASSERT_FALSE(img.empty()) << name;
        cv::resize(img, img, {80, 80}, 0, 0, cv::INTER_NEAREST);
        cv::copyMakeBorder(img, img, 24, 24, 24, 24, cv::BORDER_CONSTANT, cv::Scalar(255));
        const auto result = detect::detect(img, options);
        ASSERT_EQ(result.arucos.size(), 1u) << name;
        ASSERT_EQ(result.arucos[0].id, id) << name;
        ASSERT_EQ(result.arucos[0].hamming, 0) << name;
        // The black border starts one module (8 px) inside the 80 px image: at 24 + 8 = 32.
        ASSERT_LT(cv::norm(result.arucos[0].corners[0] - cv::Point2f(31.5F, 31.5F)), 0.5F) << name;
        ++checked;
    }
    EXPECT_EQ(checked, 2320);
}

namespace {

// zxing-cpp's photos without any code (../shared/data/realworld/negatives/falsepositives-1), grey.
std::vector<std::pair<fs::path, cv::Mat>> negativePhotos(const fs::path& data) {
    std::vector<std::pair<fs::path, cv::Mat>> photos;
    for (const auto& entry : fs::directory_iterator(data / "realworld" / "negatives" / "falsepositives-1")) {
        const auto ext = entry.path().extension().string();
        if (ext != ".png" && ext != ".jpg" && ext != ".jpeg") continue;
        photos.emplace_back(entry.path(), cv::imread(entry.path().string(), cv::IMREAD_GRAYSCALE));
    }
    return photos;
}

} // namespace

// Photos without any code: nothing in any mode.
TEST(Negatives, NothingIsDetectedInPhotosWithoutCodes) {
    FIMA_REQUIRE_SHARED_DATA(data);
    const auto photos = negativePhotos(data);
    for (const auto& [path, gray] : photos) {
        ASSERT_FALSE(gray.empty()) << path;
        for (auto mode : {detect::DetectMode::Dah, detect::DetectMode::Aruco, detect::DetectMode::DataMatrixBox}) {
            detect::DetectorOptions options;
            options.mode = mode;
            options.min_marker_side_px = 16;
            const auto result = detect::detect(gray, options);
            EXPECT_TRUE(result.patterns.empty()) << path;
            EXPECT_TRUE(result.arucos.empty()) << path << ": id " << result.arucos.front().id;
            EXPECT_TRUE(result.data_matrices.empty()) << path;
        }
    }
    EXPECT_EQ(photos.size(), 27U);
}

// The same photos in dm mode (bare symbols: ZXing on every candidate, the finder-pattern read,
// the whole frame): nothing.
TEST(Negatives, NothingIsReadInDmMode) {
    FIMA_REQUIRE_SHARED_DATA(data);
    detect::DetectorOptions options;
    options.mode = detect::DetectMode::DataMatrix;
    options.min_marker_side_px = 8;
    const auto photos = negativePhotos(data);
    for (const auto& [path, gray] : photos) {
        ASSERT_FALSE(gray.empty()) << path;
        const auto result = detect::detect(gray, options);
        EXPECT_TRUE(result.data_matrices.empty()) << path << ": " << result.data_matrices.front().text;
    }
    EXPECT_EQ(photos.size(), 27U);
}

namespace {

std::string slurpBinary(const fs::path& p) {
    std::ifstream in(p, std::ios::binary);
    std::stringstream s;
    s << in.rdbuf();
    return s.str();
}

struct SampleCount {
    int images = 0, passed = 0, misread = 0;
    std::vector<std::string> failed;
};

// dm mode over one zxing-cpp sample folder: expected text (.txt) or raw bytes (.bin).
SampleCount readSamples(const fs::path& dir) {
    SampleCount c;
    detect::DetectorOptions options;
    options.mode = detect::DetectMode::DataMatrix;
    options.min_marker_side_px = 8;
    std::vector<fs::path> files;
    for (const auto& e : fs::directory_iterator(dir)) {
        const auto ext = e.path().extension().string();
        if (ext == ".png" || ext == ".jpg") files.push_back(e.path());
    }
    std::sort(files.begin(), files.end());
    for (const auto& f : files) {
        const cv::Mat gray = cv::imread(f.string(), cv::IMREAD_GRAYSCALE);
        if (gray.empty()) continue;
        ++c.images;
        fs::path txt = f, bin = f;
        txt.replace_extension(".txt");
        bin.replace_extension(".bin");
        const bool use_bytes = !fs::exists(txt) && fs::exists(bin);
        const std::string want = slurpBinary(use_bytes ? bin : txt);
        const auto result = detect::detect(gray, options);
        bool pass = false;
        for (const auto& d : result.data_matrices) {
            const std::string& got = use_bytes ? d.bytes : d.text;
            if (got == want) {
                pass = true;
            } else {
                ++c.misread;
            }
        }
        c.passed += pass ? 1 : 0;
        if (!pass) c.failed.push_back(f.filename().string());
    }
    return c;
}

std::string join(const std::vector<std::string>& v) {
    std::string s;
    for (const auto& x : v)
        s += (s.empty() ? "" : ", ") + x;
    return s;
}

} // namespace

// zxing-cpp's black-box samples in dm mode: at least zxing-cpp's own pass counts (30, 13, 21;
// ../shared/data/README.md), so more than Debian's stock ZXing 1.4 reads on whole images
// (27/30 on datamatrix-1: it fails #378, distorted and mod-size-1), and no misread.
TEST(DataMatrixSamples, ZxingCppPassCountsAndNoMisreads) {
    FIMA_REQUIRE_SHARED_DATA(data);
    const fs::path root = data / "realworld" / "datamatrix";
    for (const auto& [folder, required] :
         {std::pair{"datamatrix-1", 30}, std::pair{"datamatrix-2", 13}, std::pair{"datamatrix-4", 21}}) {
        const SampleCount c = readSamples(root / folder);
        std::printf("%s: %d/%d read, %d misread; not read: %s\n", folder, c.passed, c.images, c.misread,
                    join(c.failed).c_str());
        EXPECT_EQ(c.misread, 0) << folder;
        EXPECT_GE(c.passed, required) << folder;
    }
}
