// fima-eval-frames-bench: the detector against OpenCV's detectMarkers on the evaluation's kind of
// infrared frames (the registry-less set's views, bench/registryless_views.hpp: 50 mm DAH prints
// at 60-250 mm, tilt up to 45°, defocus 0.3-1.4 px, some with 10 occluding circles), one thread: per
// frame the median of RUNS runs of each, OpenCV right after the detector on the same frame (warm,
// as a camera loop runs). Prints the median times, the ratio of the medians and the median of the
// per-frame ratios, and the detector's stage medians. Times move with a shared machine's load:
// read the ratios. Not a test.
// Usage: fima_eval_frames_bench [VIEWS [RUNS]]   (defaults 120 and 7: VIEWS clean views, a quarter on
// each of the four backgrounds, and VIEWS/6 occluded ones)
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <exception>
#include <functional>
#include <vector>

#include <opencv2/aruco.hpp>

#include "bench/bench_support.hpp"
#include "bench/registryless_views.hpp"
#include "core/detect/detector.hpp"
#include "eval/dataset.hpp"
#include "eval/readers.hpp"

using namespace fima;

namespace {

double medianOf(std::vector<double> v) {
    if (v.empty()) return 0;
    std::nth_element(v.begin(), v.begin() + static_cast<std::ptrdiff_t>(v.size() / 2), v.end());
    return v[v.size() / 2];
}

// The median time of `runs` runs of `fn`, after a warm-up run.
double medianMs(const std::function<void()>& fn, int runs) {
    fn();
    std::vector<double> t;
    for (int i = 0; i < runs; ++i) {
        const auto t0 = std::chrono::steady_clock::now();
        fn();
        t.push_back(std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count());
    }
    return medianOf(t);
}

} // namespace

static int run(int argc, char** argv) {
    const int views = argc > 1 ? bench::positiveArg(argv[1], 120) : 120;
    const int runs = argc > 2 ? bench::positiveArg(argv[2], 7) : 7;
    cv::setNumThreads(1);
    const eval::DatasetSpec spec = bench::registrylessSpec((views + 3) / 4, views / 6);
    auto dah = bench::registrylessViews(spec);
    if (!dah) {
        std::fprintf(stderr, "fima_eval_frames_bench: %s\n", dah.error().message.c_str());
        return 2;
    }
    const sim::CameraModel cam = spec.camera.geometry;
    detect::Detector detector{detect::DetectorOptions{}};
    detect::DetectionResult result;
    const auto stock = cv::aruco::getPredefinedDictionary(cv::aruco::DICT_APRILTAG_36h10);
    const auto params = cv::aruco::DetectorParameters::create();
    std::vector<double> ours, theirs, ratios, pre, contours, refine, decode;
    int read = 0;
    for (auto v : *dah) { // a copy: renderView fills in its truth
        auto m = eval::markerOf(v, spec.size_mm);
        if (!m) continue;
        auto image = eval::renderView(v, *m, cam);
        if (!image) continue;
        const cv::Mat gray = *image;
        const double a = medianMs([&] { detector.detect(gray, result); }, runs);
        read += result.patterns.empty() ? 0 : 1;
        pre.push_back(result.times.preprocess_ms);
        contours.push_back(result.times.contours_ms);
        refine.push_back(result.times.refine_ms);
        decode.push_back(result.times.decode_ms);
        const double b = medianMs(
            [&] {
                std::vector<std::vector<cv::Point2f>> corners;
                std::vector<int> ids;
                cv::aruco::detectMarkers(gray, stock, corners, ids, params);
            },
            runs);
        ours.push_back(a);
        theirs.push_back(b);
        ratios.push_back(a / b);
    }
    if (ours.empty()) {
        std::fprintf(stderr, "fima_eval_frames_bench: no frame rendered\n");
        return 2;
    }
    std::printf("fima-eval-frames-bench: %zu DAH views of the evaluation's kind (1280x720, 60-250 mm, tilt <= 45 deg, "
                "defocus 0.3-1.4 px, some occluded), %d runs each, one thread; %d read\n",
                ours.size(), runs, read);
    std::printf("fima dah %.3f ms, OpenCV 4.6 detectMarkers %.3f ms (medians over the frames): ratio of the medians "
                "%.3fx, median of the frames' ratios %.3fx\n",
                medianOf(ours), medianOf(theirs), medianOf(ours) / medianOf(theirs), medianOf(ratios));
    std::printf("fima dah stages, ms (medians): preprocess %.3f contours %.3f refine %.3f decode %.3f\n", medianOf(pre),
                medianOf(contours), medianOf(refine), medianOf(decode));
    return 0;
}

int main(int argc, char** argv) {
    try {
        return run(argc, argv);
    } catch (const std::exception& e) {
        std::fprintf(stderr, "fima_eval_frames_bench: %s\n", e.what());
        return 2;
    }
}
