#include "server/pipeline/frame_recorder.hpp"

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <ctime>
#include <fstream>

#include <opencv2/imgcodecs.hpp>

#include "server/pipeline/frame_result_json.hpp"

namespace fima::server {
namespace fs = std::filesystem;

namespace {

constexpr const char* kPrefix = "rec-";

std::string timestampName() {
    const auto now = std::chrono::system_clock::now();
    const std::time_t t = std::chrono::system_clock::to_time_t(now);
    std::tm tm{};
    gmtime_r(&t, &tm);
    const auto ms = std::chrono::duration_cast<std::chrono::milliseconds>(now.time_since_epoch()).count() % 1000;
    char buf[64];
    std::snprintf(buf, sizeof buf, "%04d%02d%02dT%02d%02d%02d.%03dZ", tm.tm_year + 1900, tm.tm_mon + 1, tm.tm_mday,
                  tm.tm_hour, tm.tm_min, tm.tm_sec, static_cast<int>(ms));
    return buf;
}

// Keeps letters, digits and '-' of a reason for a folder name.
std::string slug(const std::string& reason) {
    std::string out;
    for (const char c : reason) {
        if ((c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z') || (c >= '0' && c <= '9') || c == '-') out += c;
        if (out.size() >= 32) break;
    }
    return out.empty() ? "manual" : out;
}

} // namespace

Expected<std::unique_ptr<FrameRecorder>> FrameRecorder::create(RecorderOptions options, ResultBus& bus) {
    if (options.directory.empty()) return invalidArgument("the recorder needs a directory");
    if (options.capacity == 0) return invalidArgument("the recorder's capacity must be at least 1 frame");
    std::error_code ec;
    fs::create_directories(options.directory, ec);
    if (ec)
        return ioError("cannot create the recordings directory " + options.directory.string() + ": " + ec.message());
    auto sub = bus.subscribe(std::max<std::size_t>(options.capacity, 64));
    return std::unique_ptr<FrameRecorder>(new FrameRecorder(std::move(options), std::move(sub)));
}

FrameRecorder::FrameRecorder(RecorderOptions options, std::shared_ptr<Subscription> subscription)
    : options_(std::move(options)), subscription_(std::move(subscription)), thread_([this] { run(); }) {}

FrameRecorder::~FrameRecorder() {
    stopping_ = true;
    subscription_->close();
    if (thread_.joinable()) thread_.join();
}

void FrameRecorder::run() {
    while (!stopping_) {
        ResultPtr r = subscription_->pop(std::chrono::milliseconds(200));
        std::vector<ResultPtr> to_save;
        {
            std::unique_lock lock(mutex_);
            if (r) {
                ++stats_.frames_seen;
                std::erase_if(ring_, [&](const ResultPtr& old) {
                    return old->stream == r->stream && old->frame.gray.size() != r->frame.gray.size();
                });
                ring_.push_back(r);
                while (ring_.size() > options_.capacity)
                    ring_.pop_front();
                const bool read = r->state != FrameState::NoRead;
                auto [it, fresh] = reading_.try_emplace(r->stream, read);
                const bool stopped_reading = !fresh && it->second && !read;
                it->second = read;
                const auto now = SteadyClock::now();
                if (stopped_reading && options_.save_on_no_read &&
                    (stats_.recordings == 0 || now - last_auto_ >= options_.min_auto_interval)) {
                    last_auto_ = now;
                    to_save.assign(ring_.begin(), ring_.end());
                }
            }
        }
        synced_.notify_all();
        if (!to_save.empty()) {
            const auto written = write(to_save, "no-read"); // a failure is kept in stats()
            static_cast<void>(written);
        }
    }
}

void FrameRecorder::setCalibration(std::optional<nlohmann::json> calibration) {
    const std::lock_guard lock(mutex_);
    options_.calibration = std::move(calibration);
}

void FrameRecorder::sync() {
    std::unique_lock lock(mutex_);
    // Everything queued has been popped, and everything popped is in the ring.
    synced_.wait_for(lock, std::chrono::seconds(10),
                     [&] { return subscription_->queued() == 0 && stats_.frames_seen == subscription_->delivered(); });
}

Expected<fs::path> FrameRecorder::save(const std::string& reason) {
    std::vector<ResultPtr> frames;
    {
        const std::lock_guard lock(mutex_);
        frames.assign(ring_.begin(), ring_.end());
    }
    if (frames.empty()) return invalidArgument("nothing to record yet: no frame has been processed");
    return write(frames, reason);
}

Expected<fs::path> FrameRecorder::write(const std::vector<ResultPtr>& frames, const std::string& reason) {
    const std::lock_guard writing(write_mutex_);
    const std::string name = kPrefix + timestampName() + "-" + slug(reason);
    const fs::path final_dir = options_.directory / name;
    const fs::path tmp_dir = options_.directory / ("." + name + ".partial");
    auto fail = [&](const std::string& why) -> Expected<fs::path> {
        std::error_code ec;
        fs::remove_all(tmp_dir, ec);
        const std::lock_guard lock(mutex_);
        ++stats_.failures;
        stats_.last_error = why;
        return ioError(why);
    };
    std::error_code ec;
    fs::create_directories(tmp_dir, ec);
    if (ec) return fail("cannot create " + tmp_dir.string() + ": " + ec.message());
    std::ofstream lines(tmp_dir / "frames.jsonl");
    const auto t0 = frames.front()->frame.capture_time;
    for (std::size_t i = 0; i < frames.size(); ++i) {
        const auto& r = *frames[i];
        char file[32];
        std::snprintf(file, sizeof file, "frame-%06zu.png", i);
        try {
            if (!cv::imwrite((tmp_dir / file).string(), r.frame.gray)) {
                return fail("cannot write " + (tmp_dir / file).string());
            }
        } catch (const cv::Exception& e) { return fail("cannot write " + (tmp_dir / file).string() + ": " + e.msg); }
        const double time_ms = std::chrono::duration<double, std::milli>(r.frame.capture_time - t0).count();
        lines << nlohmann::json{{"file", file}, {"time_ms", std::max(0.0, time_ms)}, {"result", frameResultJson(r)}}
                     .dump()
              << '\n';
    }
    lines.close();
    if (!lines) return fail("cannot write " + (tmp_dir / "frames.jsonl").string());
    std::ofstream info(tmp_dir / "recording.json");
    info << nlohmann::json{{"format", "fima-recording/1"}, {"reason", reason}, {"frames", frames.size()}}.dump(2)
         << '\n';
    info.close();
    if (!info) return fail("cannot write " + (tmp_dir / "recording.json").string());
    std::optional<nlohmann::json> calibration;
    {
        const std::lock_guard lock(mutex_);
        calibration = options_.calibration;
    }
    if (calibration) {
        std::ofstream cal(tmp_dir / "calibration.json");
        cal << calibration->dump(2) << '\n';
        cal.close();
        if (!cal) return fail("cannot write " + (tmp_dir / "calibration.json").string());
    }
    fs::rename(tmp_dir, final_dir, ec);
    if (ec) return fail("cannot rename " + tmp_dir.string() + ": " + ec.message());
    {
        const std::lock_guard lock(mutex_);
        ++stats_.recordings;
        stats_.last_path = final_dir.string();
    }
    prune();
    return final_dir;
}

void FrameRecorder::prune() {
    std::vector<fs::path> recordings;
    std::error_code ec;
    for (const auto& e : fs::directory_iterator(options_.directory, ec)) {
        const std::string n = e.path().filename().string();
        if (e.is_directory() && n.rfind(kPrefix, 0) == 0) recordings.push_back(e.path());
    }
    if (recordings.size() <= options_.max_recordings) return;
    std::sort(recordings.begin(), recordings.end()); // names start with a UTC time stamp
    for (std::size_t i = 0; i + options_.max_recordings < recordings.size(); ++i)
        fs::remove_all(recordings[i], ec);
}

RecorderStats FrameRecorder::stats() const {
    const std::lock_guard lock(mutex_);
    return stats_;
}

} // namespace fima::server
