// fima-bench: the detector against its peers on the same frames, in the same run, one thread.
// Prints the median time per frame of each reader and its ratio to OpenCV's ArUco detector, for
// synthetic IR frames at 640x480, 1280x720 and 1920x1080, with one DAH pattern and with none.
// Times are medians over repeated runs on a shared machine: read the ratios, not the absolutes.
// Heap allocations and bytes per frame are counted by the replaced allocator
// (tests/support/alloc_counter.hpp) on the same runs, after a warm-up run on the frame.
#include <ZXing/ReadBarcode.h>
#include <apriltag/apriltag.h>
#include <apriltag/tag36h10.h>

#include <algorithm>
#include <charconv>
#include <chrono>
#include <cstdint>
#include <cstdio>
#include <functional>
#include <string>
#include <string_view>
#include <vector>

#include <opencv2/aruco.hpp>
#include <opencv2/core.hpp>

#include "core/detect/detector.hpp"
#include "core/marker/marker.hpp"
#include "core/sim/scene.hpp"
#include "tests/support/alloc_counter.hpp"

using namespace fima;

namespace {

template <typename T>
T medianOf(std::vector<T> v) {
    std::nth_element(v.begin(), v.begin() + static_cast<std::ptrdiff_t>(v.size() / 2), v.end());
    return v[v.size() / 2];
}

// Median time and heap use of one run of `fn`, after a warm-up run (lazy tables, caches).
struct Measure {
    double ms = 0;
    std::uint64_t allocations = 0, bytes = 0;
};
Measure measure(const std::function<void()>& fn, int repeats) {
    std::vector<double> t;
    std::vector<std::uint64_t> allocations, bytes;
    fn();
    for (int i = 0; i < repeats; ++i) {
        const auto t0 = std::chrono::steady_clock::now();
        test::AllocCounts counts;
        {
            const test::AllocScope scope;
            fn();
            counts = scope.counts();
        }
        t.push_back(std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count());
        allocations.push_back(counts.allocations);
        bytes.push_back(counts.bytes);
    }
    return {medianOf(t), medianOf(allocations), medianOf(bytes)};
}

struct Frame {
    std::string name;
    cv::Mat gray;
};

std::vector<Frame> makeFrames(cv::Size size, bool with_pattern, int count) {
    marker::MarkerRequest r;
    r.payload = "DAH-pattern";
    const marker::Marker m = marker::buildMarker(r).value();
    sim::CameraModel cam;
    cam.width = size.width;
    cam.height = size.height;
    cam.fx = cam.fy = 600.0 * size.width / 1280;
    cam.cx = (size.width - 1) / 2.0;
    cam.cy = (size.height - 1) / 2.0;
    std::vector<Frame> frames;
    for (int i = 0; frames.size() < static_cast<std::size_t>(count); ++i) {
        sim::SceneOptions o;
        o.seed = static_cast<std::uint32_t>(100 + i);
        o.background = static_cast<sim::Background>(i % 4);
        o.blur_sigma_px = 0.6;
        o.noise_sigma = 3;
        o.falloff = 0.3;
        o.draw_marker = with_pattern;
        // 120-220 mm: a pattern of ~140-250 px at 1280 px.
        const sim::Pose pose = sim::facingPose(120 + (i * 37) % 100, (i * 13) % 40 - 20, (i * 7) % 30 - 15, i * 23.0);
        auto scene = sim::renderScene(m, cam, pose, o);
        if (!scene) continue;
        const cv::Mat img = scene->image;
        frames.push_back({std::to_string(i), img});
    }
    return frames;
}

// Where fima dah's time goes: the median over the frames of each stage's median time
// (DetectionResult::times), on the same frames as the rows above.
void printStages(const std::vector<Frame>& frames, detect::Detector& detector, detect::DetectionResult& result,
                 int repeats) {
    using T = detect::StageTimes;
    const std::vector<std::pair<const char*, double T::*>> stages = {
        {"preprocess", &T::preprocess_ms}, {"contours", &T::contours_ms}, {"refine", &T::refine_ms},
        {"decode", &T::decode_ms},         {"guided", &T::guided_ms},     {"outline", &T::outline_ms},
        {"combine", &T::combine_ms}};
    std::vector<std::vector<double>> per_frame(stages.size());
    for (const auto& f : frames) {
        std::vector<std::vector<double>> runs(stages.size());
        for (int i = 0; i < repeats; ++i) {
            detector.detect(f.gray, result);
            for (std::size_t s = 0; s < stages.size(); ++s)
                runs[s].push_back(result.times.*stages[s].second);
        }
        for (std::size_t s = 0; s < stages.size(); ++s)
            per_frame[s].push_back(medianOf(runs[s]));
    }
    std::printf("%-10s %-8s %-24s", "", "", "  fima dah stages, ms:");
    for (std::size_t s = 0; s < stages.size(); ++s)
        std::printf(" %s %.3f", stages[s].first, medianOf(per_frame[s]));
    std::printf(" | candidates: %d ArUco, %d DM (last frame)\n", result.candidates_aruco, result.candidates_dm);
}

} // namespace

int main(int argc, char** argv) {
    int repeats = 15;
    if (argc > 1) {
        const std::string_view arg(argv[1]);
        const auto [end, ec] = std::from_chars(arg.data(), arg.data() + arg.size(), repeats);
        if (ec != std::errc() || end != arg.data() + arg.size() || repeats < 3 || repeats > 10000) {
            std::fprintf(stderr, "usage: fima_bench [RUNS_PER_FRAME]  (3..10000, default 15)\n");
            return 2;
        }
    }
    cv::setNumThreads(1);
    const auto stock = cv::aruco::getPredefinedDictionary(cv::aruco::DICT_APRILTAG_36h10);
    const auto params = cv::aruco::DetectorParameters::create();
    apriltag_family_t* family = tag36h10_create();
    apriltag_detector_t* at = apriltag_detector_create();
    apriltag_detector_add_family_bits(at, family, 2);
    at->quad_decimate = 2;
    at->nthreads = 1;

    detect::DetectorOptions dah, aruco, dm;
    aruco.mode = detect::DetectMode::Aruco;
    dm.mode = detect::DetectMode::DataMatrix;
    // One Detector per mode and one result, reused across frames as a camera loop would.
    detect::Detector dah_detector(dah), aruco_detector(aruco), dm_detector(dm);
    detect::DetectionResult result;

    std::printf("fima-bench: median ms per frame, one thread, %d runs per frame; ratio = time / OpenCV ArUco;\n"
                "allocs, bytes: heap allocations and bytes per frame (median over the frames' medians, after a "
                "warm-up run)%s\n",
                repeats, test::allocCounterAvailable() ? "" : " [not counted: sanitizer build]");
    std::printf("%-10s %-8s %-24s %9s %7s %8s %10s %s\n", "frame", "scene", "reader", "median ms", "ratio", "allocs",
                "bytes", "found");
    for (const cv::Size size : {cv::Size(640, 480), cv::Size(1280, 720), cv::Size(1920, 1080)}) {
        for (const bool with_pattern : {true, false}) {
            const auto frames = makeFrames(size, with_pattern, 8);
            struct Row {
                const char* name;
                std::function<int(const cv::Mat&)> run;
            };
            const std::vector<Row> rows = {
                {"OpenCV 4.6 detectMarkers",
                 [&](const cv::Mat& g) {
                     std::vector<std::vector<cv::Point2f>> c;
                     std::vector<int> ids;
                     cv::aruco::detectMarkers(g, stock, c, ids, params);
                     return static_cast<int>(ids.size());
                 }},
                {"fima dah",
                 [&](const cv::Mat& g) {
                     dah_detector.detect(g, result);
                     return result.patterns.empty() ? 0 : __builtin_popcount(result.patterns[0].found);
                 }},
                {"fima aruco",
                 [&](const cv::Mat& g) {
                     aruco_detector.detect(g, result);
                     return static_cast<int>(result.arucos.size());
                 }},
                {"fima dm",
                 [&](const cv::Mat& g) {
                     dm_detector.detect(g, result);
                     return static_cast<int>(result.data_matrices.size());
                 }},
                {"fima dah, detect()",
                 [&](const cv::Mat& g) {
                     const auto r = detect::detect(g, dah);
                     return r.patterns.empty() ? 0 : __builtin_popcount(r.patterns[0].found);
                 }},
                {"libapriltag 3 (dec. 2)",
                 [&](const cv::Mat& g) {
                     image_u8_t im{g.cols, g.rows, static_cast<int32_t>(g.step), g.data};
                     zarray_t* d = apriltag_detector_detect(at, &im);
                     const int n = zarray_size(d);
                     apriltag_detections_destroy(d);
                     return n;
                 }},
                {"ZXing ReadBarcode (DM)",
                 [&](const cv::Mat& g) {
                     ZXing::DecodeHints h;
                     h.setFormats(ZXing::BarcodeFormat::DataMatrix);
                     const auto r = ZXing::ReadBarcode(
                         {g.data, g.cols, g.rows, ZXing::ImageFormat::Lum, static_cast<int>(g.step)}, h);
                     return r.isValid() ? 1 : 0;
                 }},
            };
            double reference = 0;
            for (const auto& row : rows) {
                std::vector<double> per_frame;
                std::vector<std::uint64_t> allocations, bytes;
                int found = 0;
                for (const auto& f : frames) {
                    const Measure m = measure([&] { (void)row.run(f.gray); }, repeats);
                    per_frame.push_back(m.ms);
                    allocations.push_back(m.allocations);
                    bytes.push_back(m.bytes);
                    found += row.run(f.gray);
                }
                const double ms = medianOf(per_frame);
                if (reference == 0) reference = ms;
                char res[16];
                std::snprintf(res, sizeof res, "%dx%d", size.width, size.height);
                std::printf("%-10s %-8s %-24s %9.3f %6.2fx %8llu %10llu %d in %zu frames\n", res,
                            with_pattern ? "DAH" : "none", row.name, ms, ms / reference,
                            static_cast<unsigned long long>(medianOf(allocations)),
                            static_cast<unsigned long long>(medianOf(bytes)), found, frames.size());
            }
            printStages(frames, dah_detector, result, repeats);
        }
    }
    apriltag_detector_destroy(at);
    tag36h10_destroy(family);
    return 0;
}
