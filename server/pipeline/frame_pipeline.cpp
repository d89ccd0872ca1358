#include "server/pipeline/frame_pipeline.hpp"

#include <algorithm>

#include "core/detect/detector.hpp"
#include "core/detect/image_quality.hpp"

namespace fima::server {

std::string_view frameStateName(FrameState s) {
    switch (s) {
    case FrameState::NoRead:
        return "no_read";
    case FrameState::Read:
        return "read";
    case FrameState::ValidPose:
        return "valid_pose";
    }
    return "unknown";
}

FramePipeline::FramePipeline(PipelineOptions options, ResultSink& sink, DetectFn detect)
    : options_(std::move(options)), sink_(sink), detect_(std::move(detect)) {
    int n = options_.workers;
    if (n <= 0) n = static_cast<int>(std::max(1U, std::thread::hardware_concurrency()));
    workers_.reserve(static_cast<std::size_t>(n));
    for (int i = 0; i < n; ++i)
        workers_.emplace_back([this] { workerLoop(); });
}

FramePipeline::~FramePipeline() { stop(); }

FramePipeline::StreamId FramePipeline::addStream(StreamConfig config) {
    const std::lock_guard lock(mutex_);
    auto s = std::make_unique<Stream>();
    pose::PoseStageOptions poser{config.pose.tracker, config.pose.tracks, config.pose.docking_limits};
    poser.tracks.id_count = options_.detector.id_count;
    s->poser = pose::PoseStage(poser);
    config.queue_capacity = std::max<std::size_t>(config.queue_capacity, 1);
    s->config = std::move(config);
    streams_.push_back(std::move(s));
    return streams_.size() - 1;
}

void FramePipeline::setPoseConfig(StreamId stream, PoseConfig config) {
    const std::lock_guard lock(mutex_);
    if (stream >= streams_.size()) return;
    // The tracker keeps its history and the options it was made with (addStream): a new
    // calibration or docking geometry applies from the next frame emitted.
    streams_[stream]->config.pose = std::move(config);
}

void FramePipeline::setRegistry(std::shared_ptr<const detect::MarkerRegistry> registry) {
    const std::lock_guard lock(mutex_);
    options_.detector.registry = std::move(registry);
    ++registry_generation_;
}

std::optional<std::uint64_t> FramePipeline::submit(StreamId stream, Frame frame) {
    std::unique_lock lock(mutex_);
    if (stopping_ || stream >= streams_.size()) return std::nullopt;
    Stream& s = *streams_[stream];
    const std::uint64_t seq = s.next_sequence++;
    ++s.counts.submitted;
    const auto now = SteadyClock::now();
    s.input.add(0, now);
    s.waiting.push_back({seq, std::move(frame), now});
    std::optional<std::uint64_t> dropped;
    if (s.waiting.size() > s.config.queue_capacity) {
        dropped = s.waiting.front().sequence;
        s.waiting.pop_front();
        ++s.counts.dropped;
    }
    work_cv_.notify_one();
    if (dropped) complete(s, *dropped, Done{}, lock);
    return seq;
}

void FramePipeline::workerLoop() {
    // Each worker keeps its own detector: its buffers are reused from frame to frame.
    std::unique_lock lock(mutex_);
    std::optional<detect::Detector> own;
    detect::DetectorOptions detector = options_.detector; // this worker's copy
    std::uint64_t generation = registry_generation_;
    if (!detect_) own.emplace(detector);
    while (true) {
        // Of the streams with a frame waiting, the one served longest ago goes next (round robin):
        // under overload each camera gets its share of the workers. Picking the oldest frame
        // instead starved a camera whose frames reach the reader sooner after their exposure
        // (another driver, exposure or transfer delay): the other's always looked older. Among
        // streams never served, the oldest frame first.
        Stream* next = nullptr;
        for (auto& s : streams_) {
            if (s->waiting.empty()) continue;
            if (!next || s->last_served < next->last_served ||
                (s->last_served == next->last_served &&
                 s->waiting.front().frame.capture_time < next->waiting.front().frame.capture_time))
                next = s.get();
        }
        if (!next) {
            if (stopping_) return;
            work_cv_.wait(lock);
            continue;
        }
        Waiting job = std::move(next->waiting.front());
        next->waiting.pop_front();
        ++next->in_flight;
        next->last_served = ++dispatched_;
        const bool new_registry = generation != registry_generation_;
        if (new_registry) {
            generation = registry_generation_;
            detector.registry = options_.detector.registry;
        }
        lock.unlock();
        if (new_registry && own) own->setRegistry(detector.registry);

        auto result = std::make_shared<FrameResult>();
        result->stream = next->config.name;
        result->camera_number = next->config.camera_number;
        result->sequence = job.sequence;
        result->submitted = job.submitted;
        result->detect_start = SteadyClock::now();
        try {
            if (own) {
                own->detect(job.frame.gray, result->detection);
            } else {
                result->detection = detect_(job.frame.gray, detector);
            }
        } catch (...) {
            result->detection = {}; // a detector failure is a no-read, never a dead worker
        }
        result->quality = detect::measureImageQuality(job.frame.gray);
        result->detect_end = SteadyClock::now();
        result->frame = std::move(job.frame);

        lock.lock();
        complete(*next, job.sequence, Done{std::move(result)}, lock);
    }
}

void FramePipeline::complete(Stream& s, std::uint64_t sequence, Done done, std::unique_lock<std::mutex>& lock) {
    if (done.result) --s.in_flight;
    s.ready.emplace(sequence, std::move(done));
    if (s.emitting) return; // the thread emitting will reach it
    s.emitting = true;
    while (true) {
        auto it = s.ready.find(s.next_emit);
        if (it == s.ready.end()) break;
        std::shared_ptr<FrameResult> r = std::move(it->second.result);
        s.ready.erase(it);
        ++s.next_emit;
        if (!r) continue; // dropped
        const PoseConfig pose = s.config.pose;
        lock.unlock();
        finishInOrder(s, *r, pose);
        sink_.onResult(r);
        lock.lock();
        ++s.counts.emitted;
        s.counts.no_reads += r->state == FrameState::NoRead ? 1 : 0;
        s.counts.reads += r->state != FrameState::NoRead ? 1 : 0;
        s.counts.valid_poses += r->state == FrameState::ValidPose ? 1 : 0;
        s.output.add(0, r->emitted);
        s.latency.add(r->latencyMs(), r->emitted);
        s.detect_time.add(r->detectMs(), r->emitted);
    }
    s.emitting = false;
    drained_cv_.notify_all();
}

void FramePipeline::finishInOrder(Stream& s, FrameResult& r, const PoseConfig& pose) {
    r.ordered = SteadyClock::now();
    // Intrinsics of another image size would give a wrong pose: none rather than that.
    const bool size_fits = !pose.image_size || *pose.image_size == r.frame.gray.size();
    if (size_fits) r.camera = pose.camera;
    r.pattern_size_mm = pose.pattern_size_mm;
    s.poser.setLimits(pose.tracker.pose.validity, pose.docking_limits); // live settings
    if (r.camera) {
        r.poses = s.poser.poseFrame(static_cast<std::int64_t>(r.sequence), r.detection, *r.camera, pose.pattern_size_mm,
                                    pose.docking);
    } else {
        for (const auto& p : r.detection.patterns)
            r.poses.push_back({p.payload, {}, std::nullopt});
    }
    r.state = r.detection.patterns.empty() ? FrameState::NoRead : FrameState::Read;
    for (const auto& pp : r.poses)
        if (pp.pose.valid()) r.state = FrameState::ValidPose;
    r.emitted = SteadyClock::now();
}

void FramePipeline::stop() {
    std::unique_lock lock(mutex_);
    if (stopping_ && workers_.empty()) return;
    stopping_ = true;
    for (std::size_t i = 0; i < streams_.size(); ++i) { // by index: complete() unlocks
        Stream& s = *streams_[i];
        while (!s.waiting.empty()) {
            const std::uint64_t seq = s.waiting.front().sequence;
            s.waiting.pop_front();
            ++s.counts.dropped;
            complete(s, seq, Done{}, lock);
        }
    }
    work_cv_.notify_all();
    std::vector<std::thread> workers = std::move(workers_);
    workers_.clear();
    lock.unlock();
    for (auto& w : workers)
        if (w.joinable()) w.join();
}

void FramePipeline::drain() {
    std::unique_lock lock(mutex_);
    drained_cv_.wait(lock, [&] {
        return std::all_of(streams_.begin(), streams_.end(), [](const auto& s) {
            return s->waiting.empty() && s->in_flight == 0 && s->ready.empty() && !s->emitting;
        });
    });
}

StreamStats FramePipeline::stats(StreamId stream) const {
    const std::lock_guard lock(mutex_);
    if (stream >= streams_.size()) return {};
    const Stream& s = *streams_[stream];
    StreamStats out = s.counts;
    const auto now = SteadyClock::now();
    out.waiting = s.waiting.size();
    out.in_flight = s.in_flight + s.ready.size();
    out.input_fps = s.input.ratePerSecond(now);
    out.output_fps = s.output.ratePerSecond(now);
    out.latency_ms_p50 = s.latency.percentile(0.5);
    out.latency_ms_p99 = s.latency.percentile(0.99);
    out.detect_ms_p50 = s.detect_time.percentile(0.5);
    out.detect_ms_p99 = s.detect_time.percentile(0.99);
    return out;
}

} // namespace fima::server
