#include "server/service/capture_loop.hpp"

#include <pthread.h>

#include "core/common/log_text.hpp"
#include "server/light/exposure_controller.hpp"

namespace fima::server {
namespace {

std::int64_t steadyNs() { return std::chrono::steady_clock::now().time_since_epoch().count(); }

std::chrono::steady_clock::time_point fromNs(std::int64_t ns) {
    return std::chrono::steady_clock::time_point(std::chrono::steady_clock::duration(ns));
}

std::int64_t nowMs() {
    return std::chrono::duration_cast<std::chrono::milliseconds>(std::chrono::system_clock::now().time_since_epoch())
        .count();
}

} // namespace

CaptureLoop::CaptureLoop(std::unique_ptr<FrameSource> source, FillLight* light, CaptureLoopOptions options,
                         CaptureLoopHooks hooks)
    : source_(std::move(source)), light_(light), options_(options), hooks_(std::move(hooks)), id_(source_->id()) {
    heartbeat_ns_ = steadyNs();
    last_frame_ns_ = heartbeat_ns_.load();
}

CaptureLoop::~CaptureLoop() { stop(); }

void CaptureLoop::log(EventLevel level, const std::string& message) const {
    if (hooks_.log) hooks_.log(level, "camera", message);
}

void CaptureLoop::open(const CaptureSettings& settings) {
    if (auto s = source_->open(); !s) {
        log(EventLevel::Error, id_ + ": " + s.error().message);
        setProblem(s.error().message);
    } else {
        camera_ok_ = true;
    }
    if (!options_.replay) {
        control_ = std::make_unique<CaptureControl>(*source_, light_, ExposureControlOptions{});
        controlled_ = true;
        for (const auto& problem : control_->start(settings))
            log(EventLevel::Warning, "a stored setting is not applied: " + problem);
        exposure_us_ = control_->exposure().exposure_us;
        if (light_ != nullptr) brightness_ = control_->exposure().brightness;
    }
    recordFormat();
}

// What the device took, else the format asked of it.
void CaptureLoop::recordFormat() {
    const CameraSettings now = source_->current();
    format_width_ = now.width.value_or(control_ ? control_->settings().width : 0);
    format_height_ = now.height.value_or(control_ ? control_->settings().height : 0);
    format_fps_ = now.fps.value_or(control_ ? control_->settings().fps : 0);
}

void CaptureLoop::start() {
    heartbeat_ns_ = steadyNs();
    last_frame_ns_ = heartbeat_ns_.load();
    thread_ = std::thread([this] {
        // Named for `top -H`, gdb and the watchdog's test (which freezes this thread alone).
        ::pthread_setname_np(::pthread_self(), "fima-capture");
        run();
        endFormatRequests();
    });
}

void CaptureLoop::stop() {
    stopping_ = true;
    if (thread_.joinable()) thread_.join();
    endFormatRequests(); // a loop never started answers too
    source_->close();
}

std::optional<cv::Size> CaptureLoop::imageSize() const {
    const CameraSettings now = source_->current();
    if (now.width && now.height) return cv::Size(*now.width, *now.height);
    if (control_) return cv::Size(control_->settings().width, control_->settings().height);
    return std::nullopt;
}

CaptureState CaptureLoop::state() const {
    if (finished_) return CaptureState::Finished;
    return camera_ok_ ? CaptureState::Reading : CaptureState::Lost;
}

CaptureFormat CaptureLoop::format() const { return {format_width_, format_height_, format_fps_}; }

cv::Size CaptureLoop::frameSize() const { return {frame_width_, frame_height_}; }

std::string CaptureLoop::problem() const {
    const std::lock_guard lock(problem_mutex_);
    return problem_;
}

nlohmann::json CaptureLoop::lastSkipped() const {
    const std::lock_guard lock(problem_mutex_);
    return last_skipped_;
}

std::chrono::steady_clock::time_point CaptureLoop::heartbeat() const { return fromNs(heartbeat_ns_); }

std::chrono::steady_clock::time_point CaptureLoop::lastFrame() const { return fromNs(last_frame_ns_); }

void CaptureLoop::setLightOn(bool on) { light_on_ = on; }

void CaptureLoop::setProblem(const std::string& problem) {
    const std::lock_guard lock(problem_mutex_);
    problem_ = problem;
}

void CaptureLoop::setCameraOk(bool ok) {
    if (camera_ok_.exchange(ok) != ok && hooks_.flags_changed) hooks_.flags_changed();
}

void CaptureLoop::run() {
    auto last_retry = std::chrono::steady_clock::now();
    while (!stopping_) {
        heartbeat_ns_ = steadyNs();
        serveFormatRequests();
        if (hooks_.each_round) hooks_.each_round();
        reportSkipped();
        if (finished_) { // a replay's end: nothing to read, the loop still comes round (the watchdog)
            std::this_thread::sleep_for(std::chrono::milliseconds(100));
            continue;
        }
        if (!source_->isOpen()) {
            setCameraOk(false);
            if (std::chrono::steady_clock::now() - last_retry < options_.reopen_interval) {
                std::this_thread::sleep_for(std::chrono::milliseconds(100));
                continue;
            }
            last_retry = std::chrono::steady_clock::now();
            if (auto s = source_->open(); s) {
                formatChanged(); // the device may answer another size than before
            } else {
                setProblem(s.error().message);
            }
            continue; // back (ready, no fault) with its first frame: an open that yields nothing is not
        }
        applyLiveSettings();
        if (control_) exposure_us_ = control_->exposure().exposure_us;
        if (control_ && light_ != nullptr) brightness_ = control_->exposure().brightness;
        GrabResult g = source_->grab(options_.grab_timeout);
        if (g.skipped > 0) noteSkipped(g);
        switch (g.status) {
        case GrabStatus::Ok:
            last_frame_ns_ = steadyNs();
            if (!camera_ok_) log(EventLevel::Info, id_ + " is back");
            setCameraOk(true);
            frame_width_ = g.frame.gray.cols;
            frame_height_ = g.frame.gray.rows;
            hooks_.submit(std::move(g.frame));
            break;
        case GrabStatus::Timeout:
            if (options_.replay) last_frame_ns_ = steadyNs(); // a replay waits for a frame's recorded time
            break;
        case GrabStatus::EndOfStream:
            source_->close();
            if (options_.exit_at_end) {
                finished_ = true;
                log(EventLevel::Info, id_ + ": end of the replay");
                if (hooks_.drain) hooks_.drain();
                if (hooks_.ended) hooks_.ended();
                return;
            }
            // On purpose, and visible: ready cleared, no fault, finished set, once every frame
            // taken has its result. finished_ first: ready is cameraOk() && !finished(), so no
            // publication in between shows ready with finished, or a fault.
            if (hooks_.drain) hooks_.drain();
            finished_ = true;
            camera_ok_ = false;
            log(EventLevel::Info,
                id_ + ": end of the replay: no more results (status: finished; --loop replays again)");
            if (hooks_.flags_changed) hooks_.flags_changed();
            break;
        case GrabStatus::Lost:
            // Said once a loss: a camera retried that opens and still yields nothing is the same loss.
            if (camera_ok_) log(EventLevel::Error, id_ + " lost: " + g.error);
            setProblem(g.error);
            source_->close();
            setCameraOk(false);
            break;
        }
        // The exposure loop, on the newest result (it never waits for one); in manual mode it
        // leaves exposure and brightness alone.
        if (auto r = hooks_.newest_result ? hooks_.newest_result() : nullptr; r && control_) {
            const auto decision = control_->onMeasured(measureExposure(r->frame.gray, r->detection));
            exposure_at_limit_ = !decision || decision->at_limit; // manual mode: no decision, no control
        }
        if (control_) control_->setLightOn(light_on_);
    }
}

void CaptureLoop::queueSettings(const SettingMap& changed) {
    const std::lock_guard lock(queue_mutex_);
    for (const auto& [key, value] : changed)
        settings_[key] = value;
}

// On the capture thread: what the web UI stored that applies without a restart.
void CaptureLoop::applyLiveSettings() {
    SettingMap changed;
    {
        const std::lock_guard lock(queue_mutex_);
        changed.swap(settings_);
    }
    if (changed.empty()) return;
    if (control_) {
        const CaptureSettings before = control_->settings();
        for (const auto& problem : control_->apply(changed))
            log(EventLevel::Warning, "a setting is not applied: " + problem);
        const CaptureSettings& after = control_->settings();
        if (after.width != before.width || after.height != before.height || after.fps != before.fps) formatChanged();
    }
    if (hooks_.settings_applied) hooks_.settings_applied(changed);
}

Expected<std::string> CaptureLoop::changeFormat(int width, int height, double fps) {
    if (options_.replay) {
        return "the camera is a replay (" + id_ +
               "): it keeps its recorded frame size and rate; the format is stored for a live camera";
    }
    auto request = std::make_shared<FormatRequest>();
    request->format = {width, height, fps};
    auto answer = request->done.get_future();
    {
        const std::lock_guard lock(queue_mutex_);
        if (ended_) return std::string("the capture has ended: the format applies at the next start");
        requests_.push_back(request);
    }
    // A V4L2 restart takes well under a second; the capture thread looks between two grabs.
    if (answer.wait_for(options_.format_timeout) != std::future_status::ready) {
        request->abandoned = true;
        return ioError(
            "the camera did not answer within " +
            std::to_string(std::chrono::duration_cast<std::chrono::seconds>(options_.format_timeout).count()) +
            " s: the format is not changed");
    }
    if (auto s = answer.get(); !s) return s.error();
    return std::string();
}

// On the capture thread: the formats asked for, in order, each answered.
void CaptureLoop::serveFormatRequests() {
    std::deque<std::shared_ptr<FormatRequest>> requests;
    {
        const std::lock_guard lock(queue_mutex_);
        requests.swap(requests_);
    }
    for (const auto& r : requests) {
        if (r->abandoned) continue;
        const std::string format = describeFormat(r->format.width, r->format.height, r->format.fps);
        Status s = control_ ? control_->applyFormat(r->format.width, r->format.height, r->format.fps) : Status(Done{});
        if (s) {
            log(EventLevel::Info, "format now " + format);
            formatChanged();
        } else {
            log(EventLevel::Warning, "format " + format + " refused, the previous one is kept: " + s.error().message);
        }
        r->done.set_value(std::move(s));
    }
}

// As the capture ends: requests not served are answered, later ones refused.
void CaptureLoop::endFormatRequests() {
    std::deque<std::shared_ptr<FormatRequest>> requests;
    {
        const std::lock_guard lock(queue_mutex_);
        ended_ = true;
        requests.swap(requests_);
    }
    for (const auto& r : requests)
        r->done.set_value(ioError("the capture has ended: the format is not changed"));
}

void CaptureLoop::formatChanged() {
    recordFormat();
    if (hooks_.format_changed) hooks_.format_changed();
}

void CaptureLoop::noteSkipped(const GrabResult& g) {
    skipped_frames_ += g.skipped;
    skips_unreported_ += g.skipped;
    skip_unreported_ = g.error;
    {
        const std::lock_guard lock(problem_mutex_);
        last_skipped_ = {{"time_ms", nowMs()}, {"what", logText(g.error, 2048)}};
    }
    if (hooks_.frames_skipped) hooks_.frames_skipped(); // the register moves without a result
    reportSkipped();
}

// The first skip at once, then at most one event every skip_report_interval for those since: a
// camera sending only corrupt frames gives one warning every 10 s, not 60 a second.
void CaptureLoop::reportSkipped() {
    if (skips_unreported_ == 0) return;
    const auto now = std::chrono::steady_clock::now();
    if (skips_reported_at_ && now - *skips_reported_at_ < options_.skip_report_interval) return;
    const std::string count =
        skips_unreported_ == 1 ? std::string("1 frame") : std::to_string(skips_unreported_) + " frames";
    const std::string since = skips_reported_at_ ? " since the last warning" : "";
    log(EventLevel::Warning, id_ + ": " + count + " skipped" + since + " (" + std::to_string(skipped_frames_.load()) +
                                 " since start), the last: " + skip_unreported_);
    skips_reported_at_ = now;
    skips_unreported_ = 0;
    skip_unreported_.clear();
}

} // namespace fima::server
