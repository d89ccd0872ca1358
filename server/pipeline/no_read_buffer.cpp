#include "server/pipeline/no_read_buffer.hpp"

#include <algorithm>
#include <cstdio>
#include <fstream>
#include <iterator>

#include <sys/statvfs.h>

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "core/common/image_decode.hpp"
#include "core/detect/detection_json.hpp"
#include "server/pipeline/frame_result_json.hpp"

namespace fima::server {
namespace fs = std::filesystem;

namespace {

// The files of frame `id`: 00000042.png and 00000042.json.
std::string fileStem(std::uint64_t id) {
    char name[24];
    std::snprintf(name, sizeof name, "%08llu", static_cast<unsigned long long>(id));
    return name;
}

// The id of a file named <digits>.png or <digits>.json, else none.
std::optional<std::uint64_t> idOf(const fs::path& file) {
    const std::string stem = file.stem().string();
    if (stem.empty() || stem.size() > 19 ||
        !std::all_of(stem.begin(), stem.end(), [](char c) { return c >= '0' && c <= '9'; }))
        return std::nullopt;
    return std::stoull(stem);
}

std::string quality(const detect::ImageQuality& q) {
    if (q.white == 0 && q.noise == 0) return "";
    char text[96];
    std::snprintf(text, sizeof text, "; image white %.0f, black %.0f, contrast %.1fx noise", q.white, q.black, q.snr());
    return text;
}

std::string jpegThumbnail(const cv::Mat& gray, int width) {
    cv::Mat small = gray;
    if (gray.cols > width && width > 0) {
        const double scale = static_cast<double>(width) / gray.cols;
        cv::resize(gray, small, cv::Size(), scale, scale, cv::INTER_AREA);
    }
    std::vector<unsigned char> jpeg;
    cv::imencode(".jpg", small, jpeg, {cv::IMWRITE_JPEG_QUALITY, 70});
    return {jpeg.begin(), jpeg.end()};
}

std::optional<std::string> readFile(const fs::path& path, std::uint64_t limit) {
    std::error_code ec;
    const auto size = fs::file_size(path, ec);
    if (ec || size > limit) return std::nullopt;
    std::ifstream in(path, std::ios::binary);
    std::string bytes((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
    if (!in && !in.eof()) return std::nullopt;
    return bytes;
}

// Written under a temporary name and renamed: a crash never leaves half a file under its name.
bool writeFile(const fs::path& path, const std::string& bytes) {
    const fs::path tmp = path.string() + ".tmp";
    {
        std::ofstream out(tmp, std::ios::binary | std::ios::trunc);
        out.write(bytes.data(), static_cast<std::streamsize>(bytes.size()));
        out.close();
        if (!out) {
            std::error_code ec;
            fs::remove(tmp, ec);
            return false;
        }
    }
    std::error_code ec;
    fs::rename(tmp, path, ec);
    if (ec) fs::remove(tmp, ec);
    return !ec;
}

} // namespace

std::string_view noReadCode(const FrameResult& r) {
    if (r.state == FrameState::ValidPose) return {};
    if (r.state == FrameState::Read) return r.camera ? "pose_not_valid" : ""; // no intrinsics: a read is all it gives
    const auto& d = r.detection;
    if (d.arucos.empty() && d.data_matrices.empty() && d.candidates_aruco == 0 && d.candidates_dm == 0)
        return "no_marker";
    return "no_pattern";
}

std::optional<NoReadReason> noReadReason(const FrameResult& r) {
    const std::string_view code = noReadCode(r);
    if (code.empty()) return std::nullopt;
    if (code == "pose_not_valid") {
        std::string statuses;
        for (const auto& p : r.poses) {
            if (!statuses.empty()) statuses += ", ";
            statuses += std::string(pose::statusName(p.pose.status));
        }
        return NoReadReason{"pose_not_valid", "pattern read, pose not valid: " +
                                                  (statuses.empty() ? "none" : statuses) + quality(r.quality)};
    }
    const auto& d = r.detection;
    if (code == "no_marker") return NoReadReason{"no_marker", "nothing marker-like found" + quality(r.quality)};
    return NoReadReason{"no_pattern", std::to_string(d.arucos.size()) + " ArUco and " +
                                          std::to_string(d.data_matrices.size()) + " Data Matrix decoded (" +
                                          std::to_string(d.candidates_aruco + d.candidates_dm) +
                                          " candidates), no pattern read" + quality(r.quality)};
}

NoReadRunRule::Keep NoReadRunRule::keep(const std::string& reason, SteadyClock::time_point t,
                                        std::chrono::milliseconds interval) {
    if (!in_run_ || reason != reason_) {
        in_run_ = true;
        reason_ = reason;
        // A pattern that flickers (read, no read, read...) or a reason that alternates starts a run
        // every frame: keeping each would PNG-encode up to 60 frames a second, and with a record
        // dir write and remove as many files. Within a quarter interval of the last kept frame a
        // new run's first frame is not kept; the run's later frames are, by the interval.
        if (kept_any_ && t >= last_kept_ && t - last_kept_ < interval / 4) return Keep::No;
        kept_any_ = true;
        last_kept_ = t;
        return Keep::FirstOfRun;
    }
    // A frame older than the last kept (a replay started again) is a new moment, not a repeat.
    if (t - last_kept_ >= interval || t < last_kept_) {
        last_kept_ = t;
        return Keep::Interval;
    }
    return Keep::No;
}

NoReadBuffer::NoReadBuffer(NoReadOptions options) : options_(std::move(options)) {
    if (!options_.directory.empty()) load();
}

NoReadBuffer::~NoReadBuffer() { stop(); }

void NoReadBuffer::start(ResultBus& bus) {
    if (thread_.joinable()) return;
    stopping_ = false;
    {
        // Four results per camera: room for a PNG encoding's time at 60 fps without a loss.
        const std::lock_guard lock(mutex_);
        const auto cameras = options_.frames > 0 ? CameraSet::all() : CameraSet::fromBits(0);
        feed_ = bus.subscribe(4 * std::max<std::size_t>(options_.cameras.size(), 1), {}, Pixels::Keep, cameras);
    }
    thread_ = std::thread([this] { run(); });
}

void NoReadBuffer::stop() {
    stopping_ = true;
    std::shared_ptr<Subscription> feed;
    {
        const std::lock_guard lock(mutex_);
        feed = feed_;
    }
    if (feed) feed->close();
    if (thread_.joinable()) thread_.join();
}

void NoReadBuffer::run() {
    std::shared_ptr<Subscription> feed;
    {
        const std::lock_guard lock(mutex_);
        feed = feed_;
    }
    while (!stopping_) {
        const ResultPtr r = feed->pop(std::chrono::milliseconds(200));
        if (r) static_cast<void>(offer(*r));
        {
            const std::lock_guard lock(mutex_);
            if (r) ++fed_;
            stats_.bus_dropped = feed->dropped();
        }
        synced_.notify_all();
    }
}

void NoReadBuffer::sync() {
    std::unique_lock lock(mutex_);
    if (!feed_) return;
    synced_.wait_for(lock, std::chrono::seconds(10),
                     [&] { return feed_->queued() == 0 && fed_ == feed_->delivered(); });
}

bool NoReadBuffer::offer(const FrameResult& r) {
    const auto why = noReadReason(r);
    NoReadRunRule::Keep keep = NoReadRunRule::Keep::No;
    int thumbnail_width = 0;
    {
        const std::lock_guard lock(mutex_);
        ++stats_.seen;
        auto& rule = rules_[r.camera_number];
        if (!why) {
            rule.read();
            return false;
        }
        ++stats_.failures;
        if (options_.frames == 0 || r.frame.gray.empty()) return false;
        keep = rule.keep(why->reason, r.frame.capture_time, options_.interval);
        if (keep == NoReadRunRule::Keep::No) {
            ++stats_.skipped_in_run;
            return false;
        }
        thumbnail_width = options_.thumbnail_width;
    }
    // Encoded outside the lock: a reader of the list never waits for a PNG.
    auto f = std::make_shared<NoReadFrame>();
    f->camera = r.camera_number;
    f->sequence = r.sequence;
    f->wall_ns = r.frame.wall_time_ns;
    f->state = std::string(frameStateName(r.state));
    f->why = *why;
    f->first_of_run = keep == NoReadRunRule::Keep::FirstOfRun;
    f->width = r.frame.gray.cols;
    f->height = r.frame.gray.rows;
    try {
        std::vector<unsigned char> png;
        // Compression level 1: a fifth of the default's time, a little larger.
        cv::imencode(".png", r.frame.gray, png, {cv::IMWRITE_PNG_COMPRESSION, 1});
        f->png.assign(png.begin(), png.end());
        f->thumbnail = jpegThumbnail(r.frame.gray, thumbnail_width);
    } catch (const cv::Exception& e) {
        const std::lock_guard lock(mutex_);
        stats_.last_error = "a no-read frame could not be encoded: " + e.msg;
        return false;
    }
    f->result = frameResultJson(r);
    f->result["camera_number"] = r.camera_number;
    f->result["camera_name"] = r.stream;
    f->result["reason"] = f->why.reason;
    f->result["detail"] = f->why.detail;
    f->result["first_of_run"] = f->first_of_run;
    f->result["image"] = {{"width", f->width}, {"height", f->height}};
    f->result["found"] = {{"arucos", detect::detectionsJson(r.detection, detect::DetectMode::Aruco)},
                          {"data_matrices", detect::detectionsJson(r.detection, detect::DetectMode::DataMatrixBox)}};
    std::vector<NoReadPtr> gone;
    {
        const std::lock_guard lock(mutex_);
        if (f->bytes() > options_.max_bytes) {
            ++stats_.too_large;
            return false;
        }
        f->id = next_id_++;
        f->result["id"] = f->id;
        frames_[f->camera].push_back(f);
        ++stats_.kept;
        gone = trimLocked(f->camera);
    }
    if (!options_.directory.empty()) {
        const std::lock_guard disk(disk_mutex_);
        bool still_kept = false;
        {
            const std::lock_guard lock(mutex_);
            const auto& list = frames_[f->camera];
            still_kept = std::any_of(list.begin(), list.end(), [&](const NoReadPtr& p) { return p->id == f->id; });
        }
        // Removed meanwhile (cleared): its files would outlive it.
        if (still_kept) writeFrame(*f);
    }
    removeFiles(gone);
    return true;
}

std::vector<NoReadPtr> NoReadBuffer::trimLocked(int camera) {
    std::vector<NoReadPtr> gone;
    auto& list = frames_[camera];
    std::uint64_t total = 0;
    for (const auto& p : list)
        total += p->bytes();
    while (!list.empty() && (list.size() > options_.frames || total > options_.max_bytes)) {
        total -= list.front()->bytes();
        gone.push_back(std::move(list.front()));
        list.pop_front();
    }
    return gone;
}

std::optional<std::uint64_t> NoReadBuffer::freeBytes() const {
    if (options_.free_bytes) return options_.free_bytes(options_.directory);
    struct statvfs fs {};
    if (::statvfs(options_.directory.c_str(), &fs) != 0) return std::nullopt;
    return static_cast<std::uint64_t>(fs.f_bavail) * fs.f_frsize;
}

// Under disk_mutex_.
void NoReadBuffer::writeFrame(const NoReadFrame& f) {
    const auto fail = [&](const std::string& why) {
        const std::lock_guard lock(mutex_);
        ++stats_.write_failures;
        stats_.last_error = why;
    };
    const std::string json = f.result.dump(2, ' ', false, nlohmann::json::error_handler_t::replace) + "\n";
    const std::uint64_t size = f.png.size() + json.size();
    if (const auto free = freeBytes(); free && *free < options_.keep_free_bytes + size) {
        return fail("no-read frame " + std::to_string(f.id) + " not written: it would leave less than the " +
                    std::to_string(options_.keep_free_bytes >> 20) + " MB kept free for the store");
    }
    std::error_code ec;
    fs::create_directories(options_.directory, ec);
    const fs::path stem = options_.directory / fileStem(f.id);
    // The JSON last: a frame is taken up at start only with its JSON, so never without its PNG.
    if (ec || !writeFile(stem.string() + ".png", f.png) || !writeFile(stem.string() + ".json", json)) {
        fs::remove(stem.string() + ".png", ec);
        return fail("no-read frame " + std::to_string(f.id) + " could not be written to " +
                    options_.directory.string());
    }
    const std::lock_guard lock(mutex_);
    ++stats_.written;
}

void NoReadBuffer::removeFiles(const std::vector<NoReadPtr>& gone) {
    if (options_.directory.empty() || gone.empty()) return;
    const std::lock_guard disk(disk_mutex_);
    for (const auto& f : gone) {
        const fs::path stem = options_.directory / fileStem(f->id);
        std::error_code ec;
        fs::remove(stem.string() + ".json", ec);
        fs::remove(stem.string() + ".png", ec);
    }
}

void NoReadBuffer::load() {
    std::error_code ec;
    std::map<std::uint64_t, fs::path> jsons;
    std::vector<fs::path> strays;
    std::uint64_t highest = 0;
    for (const auto& e : fs::directory_iterator(options_.directory, ec)) {
        std::error_code type_ec;
        if (!e.is_regular_file(type_ec)) continue;
        const fs::path& p = e.path();
        const std::string ext = p.extension().string();
        if (ext == ".tmp") {
            strays.push_back(p); // a write a crash interrupted
            continue;
        }
        const auto id = idOf(p);
        if (!id || (ext != ".json" && ext != ".png")) continue; // not ours: left alone
        highest = std::max(highest, *id);
        if (ext == ".json") jsons[*id] = p;
        if (ext == ".png" && !fs::exists(fs::path(p).replace_extension(".json"), type_ec)) strays.push_back(p);
    }
    std::vector<NoReadPtr> gone;
    std::uint64_t loaded = 0;
    // Newest first, so that the limits keep the newest.
    for (auto it = jsons.rbegin(); it != jsons.rend(); ++it) {
        const auto [id, json_path] = *it;
        auto f = std::make_shared<NoReadFrame>();
        f->id = id;
        const fs::path png_path = fs::path(json_path).replace_extension(".png");
        const auto text = readFile(json_path, std::uint64_t{4} << 20);
        const auto png = readFile(png_path, options_.max_bytes);
        nlohmann::json j = text ? nlohmann::json::parse(*text, nullptr, false) : nlohmann::json();
        cv::Mat gray;
        if (png && !png->empty()) {
            // Through decodeImage as every image from outside: a file in the folder may be
            // anything (its size checked before OpenCV allocates; only the formats it reads right).
            auto decoded = decodeImage(std::span(reinterpret_cast<const std::uint8_t*>(png->data()), png->size()),
                                       cv::IMREAD_GRAYSCALE);
            if (decoded) gray = std::move(*decoded);
        }
        const auto& image = j.is_object() ? j.value("image", nlohmann::json::object()) : nlohmann::json();
        if (!j.is_object() || gray.empty() || !image.is_object()) {
            gone.push_back(f); // unreadable: its files go
            continue;
        }
        try {
            f->camera = j.value("camera_number", 1);
            f->sequence = j.value("sequence", std::uint64_t{0});
            f->wall_ns = j.value("capture_wall_ns", std::int64_t{0});
            f->state = j.value("state", std::string("no_read"));
            f->why = {j.value("reason", std::string()), j.value("detail", std::string())};
            f->first_of_run = j.value("first_of_run", false);
        } catch (const nlohmann::json::exception&) {
            gone.push_back(f);
            continue;
        }
        f->width = gray.cols;
        f->height = gray.rows;
        f->png = *png;
        f->thumbnail = jpegThumbnail(gray, options_.thumbnail_width);
        j["id"] = id;
        f->result = std::move(j);
        if (f->camera < 1 || f->camera > kMaxCameras) {
            gone.push_back(f);
            continue;
        }
        auto& list = frames_[f->camera];
        std::uint64_t total = f->bytes();
        for (const auto& p : list)
            total += p->bytes();
        if (list.size() >= options_.frames || total > options_.max_bytes) {
            gone.push_back(f);
            continue;
        }
        list.push_front(f);
        ++loaded;
    }
    next_id_ = highest + 1;
    stats_.loaded = loaded;
    removeFiles(gone);
    for (const auto& p : strays)
        fs::remove(p, ec);
}

std::vector<NoReadPtr> NoReadBuffer::list(int camera) const {
    const std::lock_guard lock(mutex_);
    const auto it = frames_.find(camera);
    if (it == frames_.end()) return {};
    return {it->second.rbegin(), it->second.rend()};
}

NoReadPtr NoReadBuffer::find(std::uint64_t id) const {
    const std::lock_guard lock(mutex_);
    for (const auto& [camera, list] : frames_) {
        for (const auto& f : list)
            if (f->id == id) return f;
    }
    return nullptr;
}

std::size_t NoReadBuffer::clear(int camera) {
    std::vector<NoReadPtr> gone;
    {
        const std::lock_guard lock(mutex_);
        for (auto& [k, list] : frames_) {
            if (camera != 0 && k != camera) continue;
            gone.insert(gone.end(), list.begin(), list.end());
            list.clear();
        }
    }
    removeFiles(gone);
    return gone.size();
}

void NoReadBuffer::setLimits(std::size_t frames, std::chrono::milliseconds interval) {
    std::vector<NoReadPtr> gone;
    {
        const std::lock_guard lock(mutex_);
        options_.frames = frames;
        options_.interval = std::max(interval, std::chrono::milliseconds(0));
        for (auto& [camera, list] : frames_) {
            auto dropped = trimLocked(camera);
            gone.insert(gone.end(), dropped.begin(), dropped.end());
        }
        // Off: the bus queues nothing for it.
        if (feed_) feed_->setCameras(frames > 0 ? CameraSet::all() : CameraSet::fromBits(0));
    }
    removeFiles(gone);
}

NoReadOptions NoReadBuffer::limits() const {
    const std::lock_guard lock(mutex_);
    NoReadOptions o;
    o.frames = options_.frames;
    o.max_bytes = options_.max_bytes;
    o.interval = options_.interval;
    o.directory = options_.directory;
    o.keep_free_bytes = options_.keep_free_bytes;
    return o;
}

std::uint64_t NoReadBuffer::bytes(int camera) const {
    const std::lock_guard lock(mutex_);
    const auto it = frames_.find(camera);
    std::uint64_t total = 0;
    if (it != frames_.end())
        for (const auto& f : it->second)
            total += f->bytes();
    return total;
}

NoReadStats NoReadBuffer::stats() const {
    const std::lock_guard lock(mutex_);
    return stats_;
}

} // namespace fima::server
