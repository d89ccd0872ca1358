#include "server/pipeline/frame_recorder.hpp"

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <ctime>
#include <fstream>

#include <sys/statvfs.h>

#include <opencv2/imgcodecs.hpp>

#include "server/pipeline/frame_result_json.hpp"

namespace fima::server {
namespace fs = std::filesystem;

namespace {

constexpr const char* kPrefix = "rec-";

// For people only: the order is the sequence before it.
std::string timestampName() {
    const auto now = std::chrono::system_clock::now();
    const std::time_t t = std::chrono::system_clock::to_time_t(now);
    std::tm tm{};
    gmtime_r(&t, &tm);
    char buf[64];
    std::snprintf(buf, sizeof buf, "%04d%02d%02dT%02d%02d%02dZ", tm.tm_year + 1900, tm.tm_mon + 1, tm.tm_mday,
                  tm.tm_hour, tm.tm_min, tm.tm_sec);
    return buf;
}

// The sequence of a recording's folder name "rec-<digits>-...", 0 for one named before sequences
// ("rec-<UTC time>-...": its digits run into a 'T'), nothing for any other name.
std::optional<std::uint64_t> sequenceOf(const std::string& name) {
    if (name.rfind(kPrefix, 0) != 0) return std::nullopt;
    std::size_t i = std::char_traits<char>::length(kPrefix);
    std::uint64_t n = 0;
    std::size_t digits = 0;
    while (i < name.size() && name[i] >= '0' && name[i] <= '9' && digits < 19) {
        n = n * 10 + static_cast<std::uint64_t>(name[i] - '0');
        ++i;
        ++digits;
    }
    if (digits == 0) return std::nullopt;
    return i < name.size() && name[i] == '-' ? n : 0;
}

bool isPartial(const std::string& name) {
    return name.rfind(std::string(".") + kPrefix, 0) == 0 && name.size() > 8 &&
           name.compare(name.size() - 8, 8, ".partial") == 0;
}

std::uint64_t folderBytes(const fs::path& folder) {
    std::uint64_t total = 0;
    std::error_code ec;
    for (fs::recursive_directory_iterator it(folder, ec), end; !ec && it != end; it.increment(ec)) {
        std::error_code size_ec;
        if (it->is_regular_file(size_ec)) {
            const auto size = it->file_size(size_ec);
            if (!size_ec) total += size;
        }
    }
    return total;
}

std::string megabytes(std::uint64_t bytes) { return std::to_string((bytes + (1U << 19)) >> 20) + " MB"; }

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
    // What a kill during a save left (a folder never renamed into place) goes, and the numbering
    // goes on after the highest recording there.
    std::uint64_t partials = 0;
    std::uint64_t highest = 0;
    for (const auto& e : fs::directory_iterator(options.directory, ec)) {
        const std::string name = e.path().filename().string();
        std::error_code type_ec;
        if (!e.is_directory(type_ec)) continue;
        if (isPartial(name)) {
            std::error_code rm_ec;
            fs::remove_all(e.path(), rm_ec);
            if (!rm_ec) ++partials;
        } else if (const auto seq = sequenceOf(name)) {
            highest = std::max(highest, *seq);
        }
    }
    auto sub = bus.subscribe(std::max<std::size_t>(options.capacity, 64), {}, Pixels::Keep, options.cameras);
    std::unique_ptr<FrameRecorder> recorder(new FrameRecorder(std::move(options), std::move(sub)));
    const std::lock_guard writing(recorder->write_mutex_);
    recorder->next_sequence_ = highest + 1;
    std::uint64_t bytes = 0;
    for (const auto& r : recorder->recordings())
        bytes += r.bytes;
    const std::lock_guard lock(recorder->mutex_);
    recorder->stats_.partials_removed = partials;
    recorder->stats_.bytes = bytes;
    return recorder;
}

FrameRecorder::FrameRecorder(RecorderOptions options, std::shared_ptr<Subscription> subscription)
    : options_(std::move(options)), subscription_(std::move(subscription)), thread_([this] { run(); }) {}

std::optional<std::uint64_t> FrameRecorder::freeBytes() const {
    if (options_.free_bytes) return options_.free_bytes(options_.directory);
    struct statvfs fs {};
    if (::statvfs(options_.directory.c_str(), &fs) != 0) return std::nullopt;
    return static_cast<std::uint64_t>(fs.f_bavail) * fs.f_frsize;
}

std::vector<FrameRecorder::Recording> FrameRecorder::recordings() const {
    std::vector<Recording> out;
    std::error_code ec;
    for (const auto& e : fs::directory_iterator(options_.directory, ec)) {
        std::error_code type_ec;
        if (!e.is_directory(type_ec)) continue;
        const auto seq = sequenceOf(e.path().filename().string());
        if (!seq) continue;
        out.push_back({e.path(), *seq, folderBytes(e.path())});
    }
    // By sequence; those named before sequences by their name (a UTC time stamp), before all.
    std::sort(out.begin(), out.end(), [](const Recording& a, const Recording& b) {
        return a.sequence != b.sequence ? a.sequence < b.sequence : a.path.filename() < b.path.filename();
    });
    return out;
}

std::vector<FrameRecorder::Recording> FrameRecorder::prune(std::size_t count, std::uint64_t bytes,
                                                           std::uint64_t free_for, const fs::path& keep) {
    auto list = recordings();
    std::uint64_t used = 0;
    for (const auto& r : list)
        used += r.bytes;
    auto free = freeBytes();
    const auto over = [&] {
        return list.size() > count || (bytes > 0 && used > bytes) ||
               (free && *free < options_.keep_free_bytes + free_for);
    };
    std::size_t i = 0;
    std::uint64_t pruned = 0;
    while (over() && i < list.size()) {
        if (list[i].path == keep) {
            ++i;
            continue;
        }
        std::error_code ec;
        fs::remove_all(list[i].path, ec);
        if (ec) {
            ++i;
            continue;
        }
        used -= list[i].bytes;
        ++pruned;
        list.erase(list.begin() + static_cast<std::ptrdiff_t>(i));
        free = freeBytes();
    }
    const std::lock_guard lock(mutex_);
    stats_.pruned += pruned;
    stats_.bytes = used;
    return list;
}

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
    char sequence[24];
    std::snprintf(sequence, sizeof sequence, "%08llu", static_cast<unsigned long long>(next_sequence_));
    const std::string name = kPrefix + std::string(sequence) + "-" + timestampName() + "-" + slug(reason);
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
    // Room first: the PNGs of grey frames are at most about their raw size; the oldest
    // recordings go until this one fits the budget and leaves keep_free_bytes free.
    std::uint64_t estimate = std::uint64_t{64} * 1024;
    for (const auto& f : frames)
        estimate += f->frame.gray.total() * f->frame.gray.elemSize() + 1024;
    estimate += estimate / 64;
    const auto count = options_.max_recordings > 0 ? options_.max_recordings - 1 : 0;
    const auto budget =
        options_.max_bytes > 0 ? (options_.max_bytes > estimate ? options_.max_bytes - estimate : 1) : 0;
    prune(count, budget, estimate);
    if (options_.max_bytes > 0 && estimate > options_.max_bytes) {
        return fail("recording not saved: it would take about " + megabytes(estimate) + ", more than the " +
                    megabytes(options_.max_bytes) + " the recordings may use");
    }
    if (const auto free = freeBytes(); free && *free < options_.keep_free_bytes + estimate) {
        return fail("recording not saved: " + options_.directory.string() + " has " + megabytes(*free) +
                    " free, and a recording of about " + megabytes(estimate) + " would leave less than the " +
                    megabytes(options_.keep_free_bytes) + " kept free for the store");
    }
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
        // Something else filling the disk meanwhile: stop before the store's room is taken.
        if (const auto free = freeBytes(); free && *free < options_.keep_free_bytes) {
            return fail("recording not saved: " + options_.directory.string() + " went below the " +
                        megabytes(options_.keep_free_bytes) + " kept free while it was written");
        }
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
    ++next_sequence_;
    {
        const std::lock_guard lock(mutex_);
        ++stats_.recordings;
        stats_.last_path = final_dir.string();
    }
    // The estimate may have been short: the budget holds after the save too (never this one).
    prune(std::max<std::size_t>(options_.max_recordings, 1), options_.max_bytes, 0, final_dir);
    return final_dir;
}

RecorderStats FrameRecorder::stats() const {
    const std::lock_guard lock(mutex_);
    return stats_;
}

} // namespace fima::server
