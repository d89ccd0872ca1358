// fima-registryless-eval: how often a DAH pattern reads without a marker registry (a station whose
// payload is not registered yet, or a reader whose registry was lost), per payload kind, on the
// kind of infrared frames issue 26 names: 50 mm prints, 60-250 mm, tilt up to 45°, defocus blur
// up to 1.4 px, four backgrounds, clean and with 10 occluding circles. Not a timing benchmark.
//
// Views and imaging are the evaluation's (eval/dataset.hpp, eval/camera_model.hpp: fill light,
// noise, exposure, motion blur in 60% of the views), with two changes: the distances start at
// 60 mm, and the defocus is drawn uniformly from 0.3-1.4 px at every distance (harsher than the
// camera model's, which is sharpest at 150 mm). Every payload is read on the same views.
// Columns: no registry (dah mode, every read path that needs none) and with a registry (the
// payload and ~2000 others); wrong = any pattern with another payload. A miss is classified by
// what the frame's own symbols allow: "oracle" = a Data Matrix of the pattern decodes when
// sampled in its true finder box (the render's ground truth), so the detector lost it on the
// way (outline, corners); else the symbols did not decode even there.
// Usage: fima_registryless_eval [VIEWS [OCCLUDED [hard]]]   (defaults 200 and 200 per payload; `hard`:
// without the soft Data Matrix re-read, as before it)
#include <cstdio>
#include <cstdlib>
#include <exception>
#include <string>
#include <string_view>
#include <vector>

#include "bench/bench_support.hpp"
#include "bench/registryless_views.hpp"
#include "core/detect/candidates.hpp"
#include "core/detect/contours.hpp"
#include "core/detect/datamatrix/dm_decoder.hpp"
#include "core/detect/decode_scratch.hpp"
#include "core/detect/detector.hpp"
#include "core/detect/workspace.hpp"
#include "core/geometry/quad.hpp"
#include "eval/dataset.hpp"
#include "eval/readers.hpp"

using namespace fima;

namespace {

struct Payload {
    const char* kind;
    std::string text;
};

const std::vector<Payload>& payloads() {
    static const std::vector<Payload> p{
        {"12 ASCII", "LINE3/ST-042"},
        {"17 ASCII", "ASSEMBLY-3/ST-042"},
        {"14 B UTF-8", "Kühl-Öl/Dock"},  // ü, Ö: 2 bytes each
        {"15 B UTF-8", "Kühl-Öl/Docks"}, // ü, Ö: 2 bytes each
        {"4 ASCII", "ST-7"},
    };
    return p;
}

struct Tally {
    int frames = 0, read = 0, wrong = 0;
    int missed_oracle_reads = 0; // misses whose symbols decode in their true boxes
    int far_misses = 0;          // misses past 200 mm
    int blurred_misses = 0;      // misses with defocus above 1 px
};

double pct(int n, int of) { return of > 0 ? 100.0 * n / of : 0; }

bool readsPayload(const detect::DetectionResult& r, const std::string& payload, int& wrong) {
    bool found = false;
    for (const auto& p : r.patterns) {
        if (p.payload == payload)
            found = true;
        else
            ++wrong;
    }
    return found;
}

// Does either Data Matrix of the pattern decode when sampled in its true finder box?
bool oracleReads(const cv::Mat& image, const eval::ViewTruth& view, const detect::DetectorOptions& options,
                 detect::DecodeScratch& ws) {
    detect::ImagePyramid pyramid;
    pyramid.levels.push_back(image);
    detect::DataMatrixDetection dm;
    for (const auto& q : view.quads) {
        if (q.name != "box_top_left" && q.name != "box_bottom_right") continue;
        detect::Quad box;
        for (std::size_t k = 0; k < 4; ++k)
            box[k] = cv::Point2f(static_cast<float>(q.corners[k].x), static_cast<float>(q.corners[k].y));
        if (detect::decodeBoxedDataMatrix(pyramid, box, options, ws, dm)) return true;
    }
    return false;
}

// FIMA_DIAG: for a missed frame, how near the detector's candidate quads come to each true box
// (largest corner error over the best cyclic match, after refinement) and whether that quad reads.
void diagnose(const cv::Mat& image, const eval::ViewTruth& view, const detect::DetectorOptions& options,
              detect::DecodeScratch& ws) {
    detect::DetectorWorkspace w;
    std::vector<int> levels;
    detect::candidateLevels(options, image.size(), levels);
    detect::ImagePyramid pyramid;
    detect::buildPyramid(image, levels.back() + 2, pyramid);
    std::vector<cv::Mat> binaries(levels.size());
    std::vector<detect::ContourTree> trees(levels.size());
    for (std::size_t i = 0; i < levels.size(); ++i) {
        detect::binarize(pyramid.levels[static_cast<std::size_t>(levels[i])], options, binaries[i], w.threshold);
        detect::findContourTree(binaries[i], trees[i]);
    }
    detect::Candidates cands;
    detect::filterContours(trees, levels, image.size(), options, w.filter, cands);
    std::vector<std::pair<detect::Quad, int>> quads; // quad, level
    for (const auto& r : cands.dm_regions)
        quads.emplace_back(r.box, r.level);
    for (const auto& c : cands.arucos)
        quads.emplace_back(c.quad, c.level);
    std::printf("  miss: %.0f mm, blur %.2f, motion %.1f, ink %.2f, %zu dm regions, %zu quads\n", view.distance_mm,
                view.imaging.blur_sigma_px, view.imaging.motion_blur_px, view.imaging.ink_reflectance,
                cands.dm_regions.size(), cands.arucos.size());
    for (const auto& q : view.quads) {
        if (q.name != "box_top_left" && q.name != "box_bottom_right") continue;
        double best = 1e9;
        detect::Quad best_q{};
        for (auto [quad, level] : quads) {
            const double search = std::clamp(0.04 * geometry::quadMeanSide(quad), 2.0, 6.0) + 0.75 * (1 << level);
            quad = detect::refineQuad(image, quad, search, w.refine);
            for (int shift = 0; shift < 4; ++shift) {
                double worst = 0;
                for (std::size_t k = 0; k < 4; ++k) {
                    const auto& t = q.corners[(k + static_cast<std::size_t>(shift)) % 4];
                    worst = std::max(worst, std::hypot(quad[k].x - t.x, quad[k].y - t.y));
                }
                if (worst < best) {
                    best = worst;
                    best_q = quad;
                }
            }
        }
        detect::DataMatrixDetection dm;
        const bool reads = best < 1e8 && detect::decodeBoxedDataMatrix(pyramid, best_q, options, ws, dm);
        std::printf("    %s: nearest candidate %.2f px off, %s\n", q.name.c_str(), best,
                    reads ? "reads" : "does not read");
    }
}

} // namespace

static int run(int argc, char** argv) {
    const int views = argc > 1 ? bench::positiveArg(argv[1], 200) : 200;
    const int occluded = argc > 2 ? bench::positiveArg(argv[2], 200) : 200;
    const eval::DatasetSpec spec = bench::registrylessSpec((views + 3) / 4, occluded);
    auto views_or = bench::registrylessViews(spec);
    if (!views_or) {
        std::fprintf(stderr, "fima_registryless_eval: %s\n", views_or.error().message.c_str());
        return 2;
    }
    const std::vector<eval::ViewTruth>& dah = *views_or;
    std::vector<std::string> texts;
    for (const auto& p : payloads())
        texts.push_back(p.text);
    auto registry = eval::plantRegistry(texts);
    if (!registry) {
        std::fprintf(stderr, "fima_registryless_eval: %s\n", registry.error().message.c_str());
        return 2;
    }
    const bool diag = std::getenv("FIMA_DIAG") != nullptr; // NOLINT(concurrency-mt-unsafe): before any thread
    const bool hard = argc > 3 && std::string_view(argv[3]) == "hard";
    detect::DetectorOptions bare;
    bare.read_dm_soft = !hard;
    detect::DetectorOptions with_registry = bare;
    with_registry.registry = *registry;
    detect::Detector no_reg(bare), reg(with_registry);
    detect::DetectionResult result;
    detect::DecodeScratch ws;
    const sim::CameraModel cam = spec.camera.geometry;

    std::printf("fima registry-less reads: 50 mm DAH, 1280x720, f = 600 px, 60-250 mm, tilt <= 45 deg, defocus "
                "0.3-1.4 px, %d clean and %d occluded views (10 circles) per payload%s\n\n",
                static_cast<int>(dah.size()) - occluded, occluded, hard ? "; soft Data Matrix re-read off" : "");
    std::printf("| payload | bytes | DM | set | no registry | wrong | with registry | wrong | misses: oracle reads "
                "/ > 200 mm / blur > 1 px |\n|---|---|---|---|---|---|---|---|---|\n");
    for (const auto& p : payloads()) {
        Tally t[2][2]; // [occluded][registry]
        int symbol_size = 0;
        for (auto v : dah) {
            v.payload = p.text;
            auto m = eval::markerOf(v, spec.size_mm);
            if (!m) {
                std::fprintf(stderr, "fima_registryless_eval: %s\n", m.error().message.c_str());
                return 2;
            }
            auto image = eval::renderView(v, *m, cam);
            if (!image) continue;
            for (int r = 0; r < 2; ++r) {
                (r ? reg : no_reg).detect(*image, result);
                Tally& x = t[v.occluded ? 1 : 0][r];
                ++x.frames;
                if (readsPayload(result, p.text, x.wrong)) {
                    ++x.read;
                    for (const auto& pat : result.patterns) {
                        if (pat.dm_top_left) symbol_size = pat.dm_top_left->symbol_size;
                    }
                    continue;
                }
                if (r == 1) continue;
                if (oracleReads(*image, v, bare, ws)) ++x.missed_oracle_reads;
                if (diag && !v.occluded) diagnose(*image, v, bare, ws);
                if (v.distance_mm > 200) ++x.far_misses;
                if (v.imaging.blur_sigma_px > 1) ++x.blurred_misses;
            }
        }
        for (int o = 0; o < 2; ++o) {
            const Tally& a = t[o][0];
            const Tally& b = t[o][1];
            std::printf("| %s | %zu | %dx%d | %s | %.1f%% (%d/%d) | %d | %.1f%% (%d/%d) | %d | %d / %d / %d |\n",
                        p.kind, p.text.size(), symbol_size, symbol_size, o ? "occluded" : "clean",
                        pct(a.read, a.frames), a.read, a.frames, a.wrong, pct(b.read, b.frames), b.read, b.frames,
                        b.wrong, a.missed_oracle_reads, a.far_misses, a.blurred_misses);
            std::fflush(stdout);
        }
    }
    return 0;
}

int main(int argc, char** argv) {
    try {
        return run(argc, argv);
    } catch (const std::exception& e) {
        std::fprintf(stderr, "fima_registryless_eval: %s\n", e.what());
        return 1;
    }
}
