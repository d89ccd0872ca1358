// fima-sequence-eval: docking approaches through the real frame pipeline (not a timing benchmark):
// the share of frames with a valid pose after the first lock, per read-path set, clean and with
// 10 occluding circles in every frame (a new random set each frame). Each approach is rendered
// once (1280x720, f = 600 px, 50 mm DAH, one of the four backgrounds) and replayed through a
// FramePipeline (2 workers, frames in order, no frame dropped) three times: the paper's rule
// with dmbox and the joint Data Matrix read; + ids+registry and dm+registry (a registry of ~2000 payloads);
// + tracked. A pattern read with another payload than the approach's is counted as wrong.
// "After lock": from the first frame with a valid pose to the last frame of the approach.
// Usage: fima_sequence_eval [APPROACHES [FRAMES_PER_APPROACH]]   (defaults 8 and 240)
#include <cstdio>
#include <exception>
#include <mutex>
#include <random>
#include <string>
#include <string_view>
#include <vector>

#include "bench/bench_support.hpp"
#include "core/common/heap.hpp"
#include "core/marker/marker.hpp"
#include "core/sim/scene.hpp"
#include "server/pipeline/frame_pipeline.hpp"
#include "tests/support/read_path_eval.hpp"

using namespace fima;

namespace {

class Collect : public server::ResultSink {
  public:
    void onResult(const std::shared_ptr<const server::FrameResult>& r) override {
        const std::lock_guard lock(mutex_);
        results.push_back(r);
    }
    std::mutex mutex_;
    std::vector<std::shared_ptr<const server::FrameResult>> results;
};

enum Paths : std::size_t { kDmBox, kIds, kTracked, kPaths };
constexpr std::array<const char*, kPaths> kPathNames{"paper + dmbox + dm-joint", "+ ids, dm+registry", "+ tracked"};

struct Tally {
    int after_lock = 0, valid_after_lock = 0, wrong = 0, tracked = 0, never_locked = 0, longest_gap = 0;
};

// One approach: from ~450 mm to ~110 mm, drifting sideways and turning, with a little wobble.
std::vector<sim::Pose> approachPoses(std::mt19937& rng, int frames) {
    std::uniform_real_distribution<double> u(-1, 1);
    const double yaw0 = 25 * u(rng), pitch0 = 10 * u(rng), x0 = 40 * u(rng), y0 = 20 * u(rng);
    const double far = 420 + 30 * u(rng), near = 110 + 10 * u(rng);
    std::vector<sim::Pose> out;
    for (int k = 0; k < frames; ++k) {
        const double s = static_cast<double>(k) / std::max(1, frames - 1);
        const double wobble = 0.6 * std::sin(0.21 * k);
        out.push_back(sim::facingPose(far + (near - far) * s, yaw0 * (1 - s) + wobble, pitch0 * (1 - s), 2 * wobble,
                                      {x0 * (1 - s), y0 * (1 - s)}));
    }
    return out;
}

Tally runThrough(const std::vector<cv::Mat>& frames, const std::string& payload, Paths paths) {
    Collect sink;
    server::PipelineOptions o;
    o.workers = 2;
    o.detector.read_dm_box_alone = true;
    if (paths >= kIds) o.detector.registry = test::evalRegistry();
    server::FramePipeline pipeline(o, sink);
    server::StreamConfig sc;
    sc.name = "approach";
    sc.queue_capacity = frames.size();
    pose::CameraIntrinsics intr;
    intr.matrix = sim::CameraModel{}.matrix();
    sc.pose.camera = intr;
    sc.pose.tracks.enabled = paths >= kTracked;
    const auto id = pipeline.addStream(sc);
    for (std::size_t k = 0; k < frames.size(); ++k) {
        server::Frame f;
        f.source_id = "sim";
        f.source_sequence = k;
        f.capture_time = server::SteadyClock::now();
        f.gray = frames[k];
        pipeline.submit(id, f);
    }
    pipeline.drain();
    Tally t;
    bool locked = false;
    int gap = 0;
    for (const auto& r : sink.results) {
        bool valid = false;
        for (std::size_t i = 0; i < r->detection.patterns.size(); ++i) {
            if (r->detection.patterns[i].payload != payload) {
                ++t.wrong;
                continue;
            }
            if (r->poses[i].pose.valid()) valid = true;
            if (r->detection.patterns[i].read_by == detect::ReadBy::Tracked) ++t.tracked;
        }
        locked = locked || valid;
        if (!locked) continue;
        ++t.after_lock;
        t.valid_after_lock += valid ? 1 : 0;
        gap = valid ? 0 : gap + 1;
        t.longest_gap = std::max(t.longest_gap, gap);
    }
    t.never_locked = locked ? 0 : 1;
    return t;
}

int run(int argc, char** argv) {
    const int approaches = argc > 1 ? bench::positiveArg(argv[1], 8) : 8;
    const int frames = argc > 2 ? bench::positiveArg(argv[2], 240) : 240;
    std::printf("fima sequence eval: %d approaches of %d frames (450 -> 110 mm), 50 mm DAH, 1280x720, f = 600 px\n\n",
                approaches, frames);
    std::printf("| frames | read paths | frames after lock | valid pose after lock | longest gap | tracked | wrong | "
                "never locked |\n|---|---|---|---|---|---|---|---|\n");
    const auto& payloads = test::evalPayloads();
    for (const int occluders : {0, 10}) {
        std::array<Tally, kPaths> sum{};
        for (int a = 0; a < approaches; ++a) {
            std::mt19937 rng(static_cast<std::uint32_t>(1000 * occluders + a + 1));
            const std::string& payload = payloads[static_cast<std::size_t>(a) % payloads.size()];
            marker::MarkerRequest req;
            req.payload = payload;
            const auto m = marker::buildMarker(req).value();
            std::vector<cv::Mat> images;
            const auto poses = approachPoses(rng, frames);
            for (std::size_t k = 0; k < poses.size(); ++k) {
                sim::SceneOptions so;
                so.seed = rng();
                so.background = static_cast<sim::Background>(a % 4);
                so.noise_sigma = 2.5;
                so.blur_sigma_px = 0.6;
                so.falloff = 0.2;
                so.occluding_circles = occluders;
                images.push_back(sim::renderScene(m, sim::CameraModel{}, poses[k], so).value().image);
            }
            for (std::size_t p = 0; p < kPaths; ++p) {
                const Tally t = runThrough(images, payload, static_cast<Paths>(p));
                sum[p].after_lock += t.after_lock;
                sum[p].valid_after_lock += t.valid_after_lock;
                sum[p].wrong += t.wrong;
                sum[p].tracked += t.tracked;
                sum[p].never_locked += t.never_locked;
                sum[p].longest_gap = std::max(sum[p].longest_gap, t.longest_gap);
            }
        }
        for (std::size_t p = 0; p < kPaths; ++p) {
            const Tally& t = sum[p];
            std::printf("| %s | %s | %d | %.2f%% | %d | %d | %d | %d |\n", occluders ? "10 occluders" : "clean",
                        kPathNames[p], t.after_lock, t.after_lock ? 100.0 * t.valid_after_lock / t.after_lock : 0.0,
                        t.longest_gap, t.tracked, t.wrong, t.never_locked);
            std::fflush(stdout);
        }
    }
    return 0;
}

} // namespace

int main(int argc, char** argv) {
    keepFreedMemoryForReuse(); // a batch of rendered frames (core/common/heap.hpp)
    try {
        return run(argc, argv);
    } catch (const std::exception& e) { std::fprintf(stderr, "fima_sequence_eval: %s\n", e.what()); }
    return 1;
}
