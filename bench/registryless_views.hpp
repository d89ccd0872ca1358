// The registry-less set's views (issue 26's kind of infrared frames), for the benchmark programs
// that read or time it: the evaluation's DAH views (eval/dataset.hpp) from 60 mm, seed 26, with
// the defocus drawn uniformly from 0.3-1.4 px at every distance (harsher than the camera model's,
// which is sharpest at 150 mm).
#pragma once

#include <random>
#include <vector>

#include "core/common/expected.hpp"
#include "eval/dataset.hpp"

namespace fima::bench {

// `views` clean views per background and `occluded` occluded ones.
inline eval::DatasetSpec registrylessSpec(int views_per_background, int occluded) {
    eval::DatasetSpec spec;
    spec.views = views_per_background;
    spec.occluded = occluded;
    spec.min_distance_mm = 60;
    spec.seed = 26;
    return spec;
}

// The DAH views of `spec`'s plan, each with its defocus redrawn from its own seed.
inline Expected<std::vector<eval::ViewTruth>> registrylessViews(const eval::DatasetSpec& spec) {
    auto plan = eval::planDataset(spec);
    if (!plan) return plan.error();
    std::vector<eval::ViewTruth> dah;
    for (auto& v : *plan) {
        if (v.kind != marker::MarkerKind::Dah) continue;
        std::mt19937 rng(v.imaging.seed);
        v.imaging.blur_sigma_px = 0.3 + 1.1 * std::uniform_real_distribution<double>(0, 1)(rng);
        dah.push_back(v);
    }
    return dah;
}

} // namespace fima::bench
