// fima-read-paths-eval: the detection rate of each read path on synthetic infrared frames (not a
// timing benchmark). The same frames are read with the paper's rule only, with the dmbox read
// added, with the joint Data Matrix read added, and with the ids+registry read added (a registry
// of ~2000 payloads); every pattern read
// with another payload than the frame's is counted as wrong. Sets: random views as in
// tests/core/detect/test_detector_scenes.cpp (1280x720, f = 600 px, pattern 120-400 px, tilt up to
// 45 degrees), clean and with 10 occluding circles; then views at fixed distances out to where no
// Data Matrix decodes. Prints the Markdown table of docs/detector.md.
// Usage: fima_read_paths_eval [FRAMES_PER_SET [FRAMES_PER_DISTANCE]]   (defaults 300 and 60)
#include <cstdio>
#include <exception>
#include <string>
#include <string_view>

#include "bench/bench_support.hpp"
#include "core/common/heap.hpp"
#include "tests/support/read_path_eval.hpp"

using namespace fima;

namespace {

double pct(int n, int of) { return of > 0 ? 100.0 * n / of : 0; }

void printRow(const test::ViewSet& set, const test::ReadPathEval& e) {
    const auto& t = e.tally;
    const auto& all = t[test::kWithRegistrySymbol];
    int wrong = 0;
    for (const auto& x : t)
        wrong += x.wrong;
    const auto by = [&all](detect::ReadBy r) { return all.by[static_cast<std::size_t>(r)]; };
    std::printf(
        "| %-26s | %5d | %6.1f%% | %6.1f%% | %6.1f%% | %6.1f%% | %6.1f%% | %4d / %4d / %4d / %4d / %4d | %5d |\n",
        set.name.c_str(), all.frames, pct(t[test::kPaperOnly].read, all.frames),
        pct(t[test::kWithDmBox].read, all.frames), pct(t[test::kWithJoint].read, all.frames),
        pct(t[test::kWithIdsRegistry].read, all.frames), pct(all.read, all.frames), by(detect::ReadBy::DataMatrix),
        by(detect::ReadBy::DataMatrixBox), by(detect::ReadBy::JointDataMatrix), by(detect::ReadBy::IdsRegistry),
        by(detect::ReadBy::RegistrySymbol), wrong);
    std::fflush(stdout);
}

} // namespace

static int run(int argc, char** argv) {
    const int frames = argc > 1 ? bench::positiveArg(argv[1], 300) : 300;
    const int per_distance = argc > 2 ? bench::positiveArg(argv[2], 60) : 60;
    std::printf("fima read paths: 50 mm DAH, 1280x720, f = 600 px; payloads");
    for (const auto& p : test::evalPayloads())
        std::printf(" '%s'", p.c_str());
    std::printf("; registry of %zu payloads (%zu id-pair collisions)\n\n", test::evalRegistry()->size(),
                test::evalRegistry()->collisions().size());
    std::printf("| %-26s | %5s | %7s | %7s | %7s | %7s | %7s | %32s | %5s |\n", "frames", "n", "paper", "+dmbox",
                "+joint", "+ids", "+dm+reg", "dm+aruco/dmbox/joint/ids/dm+reg", "wrong");
    std::printf(
        "|----------------------------|-------|---------|---------|---------|---------|---------|----------------"
        "------------------|-------|\n");
    double worst_ids_rms = 0, worst_ids_share = 0;
    int violations = 0;
    auto report = [&](const test::ViewSet& set) {
        const auto e = test::evaluateReadPaths(set);
        printRow(set, e);
        worst_ids_rms = std::max(worst_ids_rms, e.tally[test::kWithIdsRegistry].worst_ids_rms_px);
        worst_ids_share = std::max(worst_ids_share, e.tally[test::kWithIdsRegistry].worst_ids_rms_limit);
        violations += e.monotonic_violations;
    };
    report({"clean, random views", frames, 0, test::ViewRange{}, 7});
    report({"10 occluders, random views", frames, 10, test::ViewRange{}, 11});
    for (const int occluders : {0, 10}) {
        for (const double d : {150.0, 250.0, 350.0, 450.0, 550.0, 650.0, 750.0}) {
            char name[64];
            std::snprintf(name, sizeof name, "%s %3.0f mm, tilt <= 30", occluders ? "occl." : "clean", d);
            const test::ViewRange at{0, 0, 30, 1.0, d};
            report({name, per_distance, occluders, at, static_cast<std::uint32_t>(d) + 13U * occluders});
        }
    }
    std::printf("\nworst layout RMS of an ids+registry read: %.2f px; closest to its limit: %.0f%% of it\n"
                "frames a path set read and the next did not: %d\n",
                worst_ids_rms, 100 * worst_ids_share, violations);
    return 0;
}

int main(int argc, char** argv) {
    keepFreedMemoryForReuse(); // a batch of rendered frames (core/common/heap.hpp)
    try {
        return run(argc, argv);
    } catch (const std::exception& e) {
        std::fprintf(stderr, "fima_read_paths_eval: %s\n", e.what());
        return 1;
    }
}
