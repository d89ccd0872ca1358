// fima-render-bench (Google Benchmark): the cost of one simulated infrared frame, which is what
// `fima eval table1` and `fima eval docking` spend most of their time on, beside the detector
// reading the same frame (the ratio render / detect is what to read on a shared machine).
// Frames as `fima eval docking` renders them: 1280x720, the infrared camera model of Table 1
// (fill light with its inverse-square fall-off, vignetting, shot and read noise, defocus, gamma),
// a 50 mm DAH pattern 150-250 mm ahead. The heap keeps freed memory as `fima eval` does
// (core/common/heap.hpp); `--default-heap` runs with glibc's own policy instead.
#include <benchmark/benchmark.h>

#include <random>
#include <string_view>

#include <opencv2/core.hpp>

#include "core/common/heap.hpp"
#include "core/detect/detector.hpp"
#include "core/marker/marker.hpp"
#include "core/sim/scene.hpp"
#include "eval/camera_model.hpp"
#include "tests/support/dah_marker.hpp"

using namespace fima;

namespace {

const marker::Marker& dahMarker() {
    static const marker::Marker m = test::dahMarker("DAH-pattern");
    return m;
}

struct View {
    sim::Pose pose;
    sim::SceneOptions options;
};

View dockingView(double distance_mm, bool motion_blur) {
    std::mt19937 rng(7);
    View v{sim::facingPose(distance_mm, 4, -3, 2, {3, -2}), eval::drawImaging(eval::CameraSetup{}, distance_mm, rng)};
    v.options.motion_blur_px = motion_blur ? 2.5 : 0;
    v.options.motion_blur_deg = 0;
    v.options.seed = 11;
    return v;
}

void BM_RenderIrFrame(benchmark::State& state) {
    const View v = dockingView(static_cast<double>(state.range(0)), state.range(1) != 0);
    const sim::CameraModel cam;
    for (auto _ : state) { // NOLINT(clang-analyzer-deadcode.DeadStores): the library's loop
        auto scene = sim::renderScene(dahMarker(), cam, v.pose, v.options);
        if (!scene) state.SkipWithError(scene.error().message.c_str());
        benchmark::DoNotOptimize(scene);
    }
}
BENCHMARK(BM_RenderIrFrame)
    ->ArgNames({"mm", "motion_blur"})
    ->Args({150, 0})
    ->Args({250, 0})
    ->Args({150, 1})
    ->Unit(benchmark::kMillisecond);

void BM_DetectIrFrame(benchmark::State& state) {
    const View v = dockingView(static_cast<double>(state.range(0)), false);
    const cv::Mat image = sim::renderScene(dahMarker(), sim::CameraModel{}, v.pose, v.options).value().image;
    detect::Detector detector{detect::DetectorOptions{}};
    detect::DetectionResult result;
    for (auto _ : state) { // NOLINT(clang-analyzer-deadcode.DeadStores): the library's loop
        detector.detect(image, result);
        if (result.patterns.empty()) state.SkipWithError("the pattern was not read");
        benchmark::DoNotOptimize(result);
    }
}
BENCHMARK(BM_DetectIrFrame)->ArgNames({"mm"})->Arg(150)->Arg(250)->Unit(benchmark::kMillisecond);

} // namespace

int main(int argc, char** argv) {
    // --default-heap: glibc's own heap policy, to see what keepFreedMemoryForReuse() saves.
    bool default_heap = false;
    for (int i = 1; i < argc; ++i) {
        if (std::string_view(argv[i]) == "--default-heap") {
            default_heap = true;
            for (int j = i; j + 1 < argc; ++j)
                argv[j] = argv[j + 1];
            --argc;
            break;
        }
    }
    if (!default_heap) keepFreedMemoryForReuse();
    cv::setNumThreads(1);
    benchmark::Initialize(&argc, argv);
    if (benchmark::ReportUnrecognizedArguments(argc, argv)) return 1;
    benchmark::RunSpecifiedBenchmarks();
    benchmark::Shutdown();
    return 0;
}
