// Heap allocations of the detector in steady state: a Detector reading frames of one DAH pattern
// into the same DetectionResult allocates nothing once its buffers have grown to the scene's
// high-water marks and its cache holds the Data Matrix grids the scene shows: a sequence read a
// second time allocates nothing. (A grid that noise or motion changed goes to ZXing, which
// allocates; DetectionResult::zxing_grid_reads says when.) Counted by the
// replaced allocator (tests/support/alloc_counter.hpp); allocation counts are deterministic, so
// this is not a timed test. Skipped, saying so, under ASan/TSan (they replace malloc).
#include <gtest/gtest.h>

#include <cstdio>
#include <functional>
#include <memory>
#include <string>
#include <vector>

#include "core/detect/dah/marker_registry.hpp"
#include "core/detect/detector.hpp"
#include "core/marker/marker.hpp"
#include "core/sim/scene.hpp"
#include "tests/support/alloc_counter.hpp"

using namespace fima;

namespace {

// Frames of one pattern about `distance_mm` away with new noise in every frame and, with
// `motion`, small motion (0.3 mm and 0.3 degree steps: a few tenths of a px to ~1 px).
// `covered` names layout quads hidden under patches (sim::SceneOptions::covered_quads).
std::vector<cv::Mat> steadyFrames(const std::string& payload, int count, double distance_mm, bool motion = true,
                                  const std::vector<std::string>& covered = {}) {
    marker::MarkerRequest r;
    r.payload = payload;
    const marker::Marker m = marker::buildMarker(r).value();
    const sim::CameraModel cam;
    std::vector<cv::Mat> frames;
    for (int i = 0; static_cast<int>(frames.size()) < count; ++i) {
        sim::SceneOptions o;
        o.seed = static_cast<std::uint32_t>(1000 + i);
        o.background = sim::Background::Plain;
        o.blur_sigma_px = 0.6;
        o.noise_sigma = 2.5;
        o.falloff = 0.2;
        o.covered_quads = covered;
        const double jitter = motion ? 0.3 * ((i * 7) % 5 - 2) : 0.0; // mm and degrees
        auto scene = sim::renderScene(m, cam, sim::facingPose(distance_mm + jitter, 12 + jitter, -8, 17 + jitter), o);
        if (scene) frames.push_back(scene->image);
    }
    return frames;
}

struct Steady {
    int frames = 0, read = 0;
    std::uint64_t allocations = 0, bytes = 0;
    int zxing_frames = 0;                // frames where a grid went to ZXing
    std::uint64_t allocations_other = 0; // allocations in the other frames
};

// Reads `warmup` frames, then counts the heap use of reading the rest.
Steady readSteadily(detect::Detector& detector, detect::DetectionResult& result, const std::vector<cv::Mat>& frames,
                    int warmup, const std::function<bool(const detect::DetectionResult&)>& read) {
    Steady s;
    for (int i = 0; i < static_cast<int>(frames.size()); ++i) {
        test::AllocCounts counts;
        {
            const test::AllocScope scope;
            detector.detect(frames[static_cast<std::size_t>(i)], result);
            counts = scope.counts();
        }
        if (i < warmup) continue;
        ++s.frames;
        s.read += read(result) ? 1 : 0;
        s.allocations += counts.allocations;
        s.bytes += counts.bytes;
        if (result.zxing_grid_reads > 0) {
            ++s.zxing_frames;
        } else {
            s.allocations_other += counts.allocations;
        }
        if (counts.allocations != 0 && result.zxing_grid_reads == 0) {
            std::printf("frame %d: %llu allocations, %llu bytes\n", i,
                        static_cast<unsigned long long>(counts.allocations),
                        static_cast<unsigned long long>(counts.bytes));
        }
    }
    return s;
}

} // namespace

TEST(DetectorAllocations, CounterSeesAllocations) {
    if (!test::allocCounterAvailable()) GTEST_SKIP() << "allocation counting is off under ASan/TSan";
    // The free function builds a workspace per call: the counter must see it.
    const auto frames = steadyFrames("DAH-pattern", 1, 200);
    test::AllocCounts counts;
    {
        const test::AllocScope scope;
        const auto r = detect::detect(frames[0]);
        counts = scope.counts();
        EXPECT_FALSE(r.patterns.empty());
    }
    EXPECT_GT(counts.allocations, 10U);
}

TEST(DetectorAllocations, DahSteadyStateAllocatesNothing) {
    if (!test::allocCounterAvailable()) GTEST_SKIP() << "allocation counting is off under ASan/TSan";
    // A payload longer than the strings' short-string buffer, so that reuse of their capacity counts.
    for (const std::string payload : {"DAH-pattern", "STATION-0042-DOCK-B"}) {
        auto fullRead = [&](const detect::DetectionResult& r) {
            return r.patterns.size() == 1 && r.patterns[0].payload == payload && r.patterns[0].found == 0xF;
        };
        for (const bool motion : {false, true}) {
            // New noise in every frame (and small motion). The first pass grows the buffers to
            // the sequence's high-water marks and fills the grid cache; a second pass over the same
            // frames must allocate nothing at all, and every frame must be read in full.
            const auto frames = steadyFrames(payload, 24, 200, motion);
            // Every read path on; only the paper's rule fires on these frames.
            detect::DetectorOptions options;
            options.registry = std::make_shared<const detect::MarkerRegistry>(
                detect::MarkerRegistry::build({payload, "OTHER-1", "OTHER-2"}, options.id_count).value());
            detect::Detector detector(options);
            detect::DetectionResult result; // the same one every frame, as the API asks
            const Steady first = readSteadily(detector, result, frames, 6, fullRead);
            EXPECT_EQ(first.read, first.frames) << payload;
            std::printf("%s%s, first pass after 6 frames: %d of %d frames handed a new grid to ZXing; %llu "
                        "allocations (%llu bytes) in all, %llu in frames without ZXing\n",
                        payload.c_str(), motion ? " with motion" : "", first.zxing_frames, first.frames,
                        static_cast<unsigned long long>(first.allocations),
                        static_cast<unsigned long long>(first.bytes),
                        static_cast<unsigned long long>(first.allocations_other));
            const Steady again = readSteadily(detector, result, frames, 0, fullRead);
            EXPECT_EQ(again.read, again.frames) << payload; // every frame fully read: the workspace is exercised
            EXPECT_EQ(again.zxing_frames, 0) << payload;
            EXPECT_EQ(again.allocations, 0U) << payload << ": " << again.bytes << " bytes over " << again.frames;
        }
    }
}

// The read paths past the paper's rule, where they fire: a pattern whose ArUco markers are covered
// (read as dmbox) and one whose finder boxes are covered (read by ids and registry), in turn in
// one sequence, so that the records change roles from frame to frame.
TEST(DetectorAllocations, DmBoxAndIdsReadsAllocateNothingInSteadyState) {
    if (!test::allocCounterAvailable()) GTEST_SKIP() << "allocation counting is off under ASan/TSan";
    const std::string payload = "STATION-0042-DOCK-B";
    const auto dm_only = steadyFrames(payload, 12, 200, true, {"aruco_top_right", "aruco_bottom_left"});
    const auto ids_only = steadyFrames(payload, 12, 200, true, {"box_top_left", "box_bottom_right"});
    std::vector<cv::Mat> frames;
    for (std::size_t i = 0; i < dm_only.size(); ++i) {
        frames.push_back(dm_only[i]);
        frames.push_back(ids_only[i]);
    }
    detect::DetectorOptions options;
    options.registry = std::make_shared<const detect::MarkerRegistry>(
        detect::MarkerRegistry::build({payload, "OTHER-1"}, options.id_count).value());
    detect::Detector detector(options);
    detect::DetectionResult result;
    int by_dm_box = 0, by_ids = 0;
    auto read = [&](const detect::DetectionResult& r) {
        if (r.patterns.size() != 1 || r.patterns[0].payload != payload) return false;
        by_dm_box += r.patterns[0].read_by == detect::ReadBy::DataMatrixBox ? 1 : 0;
        by_ids += r.patterns[0].read_by == detect::ReadBy::IdsRegistry ? 1 : 0;
        return true;
    };
    const Steady first = readSteadily(detector, result, frames, 6, read);
    EXPECT_EQ(first.read, first.frames);
    by_dm_box = by_ids = 0;
    const Steady again = readSteadily(detector, result, frames, 0, read);
    EXPECT_EQ(again.read, again.frames);
    EXPECT_EQ(by_dm_box, 12);
    EXPECT_EQ(by_ids, 12);
    EXPECT_EQ(again.zxing_frames, 0);
    EXPECT_EQ(again.allocations, 0U) << again.bytes << " bytes over " << again.frames << " frames";
}

TEST(DetectorAllocations, ArucoSteadyStateAllocatesNothing) {
    if (!test::allocCounterAvailable()) GTEST_SKIP() << "allocation counting is off under ASan/TSan";
    const auto frames = steadyFrames("DAH-pattern", 24, 250);
    detect::DetectorOptions options;
    options.mode = detect::DetectMode::Aruco;
    detect::Detector detector(options);
    auto both = [](const detect::DetectionResult& r) { return r.arucos.size() == 2; };
    detect::DetectionResult result;
    const Steady first = readSteadily(detector, result, frames, 6, both);
    EXPECT_EQ(first.read, first.frames);
    const Steady again = readSteadily(detector, result, frames, 0, both);
    EXPECT_EQ(again.read, again.frames);
    EXPECT_EQ(again.zxing_frames, 0);
    EXPECT_EQ(again.allocations, 0U) << again.bytes << " bytes over " << again.frames << " frames";
}
