// The read paths measured on synthetic infrared frames (docs/detector.md "Read paths"): the same
// frames read with the paper's rule only, then with the dmbox, joint Data Matrix, ids+registry and
// dm+registry reads added in turn (a registry of the frame's payloads and ~2000 others). Shared by
// the evaluation program (bench/read_paths_eval.cpp, which prints the table in the docs) and the
// test that asserts its invariants on a smaller run (tests/core/detect/dah/test_read_paths.cpp).
// Thread-safety: none needed (one thread).
#pragma once

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <memory>
#include <random>
#include <string>
#include <vector>

#include "core/detect/dah/marker_registry.hpp"
#include "core/detect/dah/pattern_combiner.hpp"
#include "core/detect/detector.hpp"
#include "core/geometry/quad.hpp"
#include "core/marker/marker.hpp"
#include "core/sim/scene.hpp"
#include "tests/support/random_views.hpp"

namespace fima::test {

// The five option sets, each adding a path to the one before.
enum PathSet : std::size_t { kPaperOnly, kWithDmBox, kWithJoint, kWithIdsRegistry, kWithRegistrySymbol, kPathSets };
inline constexpr std::array<const char*, kPathSets> kPathSetNames{"paper's rule", "+ dmbox", "+ dm-joint",
                                                                  "+ ids+registry", "+ dm+registry"};

struct PathTally {
    int frames = 0;
    int read = 0;                   // frames where the pattern's own payload was read
    int wrong = 0;                  // patterns with another payload (must stay 0)
    std::array<int, 7> by{};        // reads by detect::ReadBy (index = its value)
    double worst_ids_rms_px = 0;    // largest layout RMS of an ids+registry read
    double worst_ids_rms_limit = 0; // the largest as a share of its acceptance limit (< 1)
};

// A set of random views (tests/support/random_views.hpp, as tests/core/detect/test_detector_scenes.cpp
// makes them), with `occluders` random circles over the pattern.
struct ViewSet {
    std::string name;
    int frames = 60;
    int occluders = 0;
    ViewRange views;
    std::uint32_t seed = 1;
};

struct ReadPathEval {
    std::array<PathTally, kPathSets> tally;
    int monotonic_violations = 0; // frames a path set read that the one after it did not
};

// The frame payloads, and the registry the ids+registry set uses (them and 2000 others).
inline const std::vector<std::string>& evalPayloads() {
    static const std::vector<std::string> p{"DAH-pattern", "ST-042/DOCK", "Dock 7 / A-12", "STATION-0042"};
    return p;
}
inline std::shared_ptr<const detect::MarkerRegistry> evalRegistry() {
    std::vector<std::string> payloads = evalPayloads();
    std::mt19937 rng(2023);
    while (payloads.size() < 2000)
        payloads.push_back("PLANT-" + std::to_string(rng() % 1000000000));
    return std::make_shared<const detect::MarkerRegistry>(
        detect::MarkerRegistry::build(payloads, marker::kDefaultIdCount).value());
}

inline ReadPathEval evaluateReadPaths(const ViewSet& set) {
    std::vector<marker::Marker> markers;
    for (const auto& p : evalPayloads()) {
        marker::MarkerRequest r;
        r.payload = p;
        markers.push_back(marker::buildMarker(r).value());
    }
    std::array<detect::DetectorOptions, kPathSets> options;
    for (std::size_t k = 0; k < kPathSets; ++k) {
        options[k].read_dm_box_alone = k >= kWithDmBox;
        options[k].read_dm_jointly = k >= kWithJoint;
    }
    options[kWithIdsRegistry].registry = options[kWithRegistrySymbol].registry = evalRegistry();
    options[kWithIdsRegistry].read_dm_by_registry = false;
    std::array<detect::Detector, kPathSets> detectors{detect::Detector(options[0]), detect::Detector(options[1]),
                                                      detect::Detector(options[2]), detect::Detector(options[3]),
                                                      detect::Detector(options[4])};
    detect::DetectionResult result;
    const sim::CameraModel cam;
    std::mt19937 rng(set.seed);
    ReadPathEval eval;
    int frames = 0;
    while (frames < set.frames) {
        const std::size_t which = static_cast<std::size_t>(frames) % markers.size();
        const RandomView v = randomView(rng, cam, set.occluders, set.views);
        auto scene = sim::renderScene(markers[which], cam, v.pose, v.options);
        if (!scene) continue; // out of view: draw another
        ++frames;
        const std::string& payload = evalPayloads()[which];
        std::array<bool, kPathSets> read{};
        for (std::size_t k = 0; k < kPathSets; ++k) {
            detectors[k].detect(scene->image, result);
            PathTally& t = eval.tally[k];
            ++t.frames;
            for (const auto& p : result.patterns) {
                if (p.payload != payload) {
                    ++t.wrong;
                    continue;
                }
                if (!read[k]) ++t.by[static_cast<std::size_t>(p.read_by)];
                read[k] = true;
                if (p.read_by == detect::ReadBy::IdsRegistry && p.aruco_top_right) {
                    const double limit = detect::idsLayoutLimitPx(geometry::quadMeanSide(p.aruco_top_right->corners));
                    t.worst_ids_rms_px = std::max(t.worst_ids_rms_px, p.layout_rms_px);
                    t.worst_ids_rms_limit = std::max(t.worst_ids_rms_limit, p.layout_rms_px / limit);
                }
            }
            t.read += read[k] ? 1 : 0;
        }
        for (std::size_t k = 1; k < kPathSets; ++k)
            eval.monotonic_violations += read[k - 1] && !read[k] ? 1 : 0;
    }
    return eval;
}

} // namespace fima::test
