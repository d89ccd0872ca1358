#include "server/camera/replay_source.hpp"

#include <algorithm>
#include <cctype>
#include <cmath>
#include <fstream>
#include <map>
#include <set>

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <opencv2/videoio.hpp>

#include "core/common/bounded_json.hpp"
#include "core/common/image_decode.hpp"

namespace fima::server {
namespace fs = std::filesystem;
namespace {

bool isImageFile(const fs::path& p) {
    std::string ext = p.extension().string();
    std::transform(ext.begin(), ext.end(), ext.begin(),
                   [](unsigned char c) { return static_cast<char>(std::tolower(c)); });
    static const std::set<std::string> kImages{".png", ".jpg", ".jpeg", ".bmp", ".pgm",
                                               ".ppm", ".tif", ".tiff", ".webp"};
    return kImages.count(ext) != 0 && p.filename().string().front() != '.';
}

// Any 8- or 16-bit, 1-, 3- or 4-channel image as 8-bit grey; empty for anything else.
cv::Mat toGray8(const cv::Mat& in) {
    cv::Mat gray;
    if (in.channels() == 1) {
        gray = in;
    } else if (in.channels() == 3) {
        cv::cvtColor(in, gray, cv::COLOR_BGR2GRAY);
    } else if (in.channels() == 4) {
        cv::cvtColor(in, gray, cv::COLOR_BGRA2GRAY);
    } else {
        return {};
    }
    if (gray.depth() == CV_16U) gray.convertTo(gray, CV_8U, 1.0 / 257);
    return gray.depth() == CV_8U ? gray : cv::Mat();
}

} // namespace

Status validate(const ReplayOptions& o) {
    if (o.path.empty()) return invalidArgument("replay path is empty");
    if (!(std::isfinite(o.fps) && o.fps > 0 && o.fps <= 1000))
        return invalidArgument("replay rate must be in (0, 1000] fps");
    return Done{};
}

ReplaySource::ReplaySource(ReplayOptions options, PacingClock clock)
    : options_(std::move(options)), clock_(std::move(clock)) {}

ReplaySource::~ReplaySource() = default;

Status ReplaySource::open() {
    close();
    if (auto valid = validate(options_); !valid) return valid.error();
    std::error_code ec;
    const fs::file_status st = fs::status(options_.path, ec);
    if (ec || !fs::exists(st)) return ioError("replay: no such file or folder: " + options_.path.string());
    if (fs::is_directory(st)) {
        if (auto s = openFolder(); !s) return s;
    } else {
        auto video = std::make_unique<cv::VideoCapture>();
        bool opened = false;
        try {
            opened = video->open(options_.path.string(), cv::CAP_FFMPEG);
        } catch (const cv::Exception& e) {
            return ioError("replay: cannot open video " + options_.path.string() + ": " + e.what());
        }
        if (!opened) return ioError("replay: " + options_.path.string() + " is not a video OpenCV can read");
        const double fps = video->get(cv::CAP_PROP_FPS);
        video_fps_ = std::isfinite(fps) && fps > 0 && fps <= 1000 ? fps : options_.fps;
        video_ = std::move(video);
    }
    open_ = true;
    next_ = 0;
    pass_frames_ = 0;
    first_time_ms_.reset();
    pass_start_ = last_due_ = clock_.now();
    return Done{};
}

Status ReplaySource::openFolder() {
    std::error_code ec;
    std::vector<fs::path> files;
    for (const auto& e : fs::directory_iterator(options_.path, ec)) {
        if (e.is_regular_file(ec) && isImageFile(e.path())) files.push_back(e.path());
    }
    if (ec) return ioError("replay: cannot list " + options_.path.string() + ": " + ec.message());
    std::sort(files.begin(), files.end(),
              [](const fs::path& a, const fs::path& b) { return a.filename() < b.filename(); });
    if (files.empty())
        return invalidArgument("replay: no images (.png, .jpg, .bmp, .pgm, .tif) in " + options_.path.string());
    entries_.clear();
    kept_bytes_ = 0;
    for (auto& f : files)
        entries_.push_back({std::move(f), std::nullopt, nlohmann::json::object(), {}});
    const fs::path meta = options_.path / kReplayMetadataFile;
    if (fs::exists(meta, ec)) return readMetadata(meta);
    return Done{};
}

Status ReplaySource::readMetadata(const fs::path& file) {
    std::ifstream in(file);
    if (!in) return ioError("replay: cannot read " + file.string());
    std::map<std::string, std::size_t> index;
    for (std::size_t i = 0; i < entries_.size(); ++i)
        index[entries_[i].file.filename().string()] = i;
    std::set<std::size_t> seen;
    std::string line;
    int number = 0;
    const auto fail = [&](const std::string& what) {
        return invalidArgument("replay: " + file.string() + " line " + std::to_string(number) + ": " + what);
    };
    while (std::getline(in, line)) {
        ++number;
        if (line.find_first_not_of(" \t\r") == std::string::npos) continue;
        // Within the JSON limits (nested at most 64 deep) before anything is built.
        auto parsed = parseBoundedJson(line);
        if (!parsed) return fail(isJsonLimitError(parsed.error().message) ? parsed.error().message : "not JSON");
        const nlohmann::json j = std::move(*parsed);
        if (!j.is_object()) return fail("not a JSON object");
        const auto f = j.find("file");
        if (f == j.end() || !f->is_string()) return fail("needs \"file\": the image's name");
        const auto it = index.find(f->get<std::string>());
        if (it == index.end()) return fail("no image '" + f->get<std::string>() + "' in the folder");
        if (!seen.insert(it->second).second) return fail("'" + it->first + "' described twice");
        Entry& e = entries_[it->second];
        for (const auto& [key, value] : j.items()) {
            if (key == "file") continue;
            if (key == "time_ms") {
                if (!value.is_number() || !std::isfinite(value.get<double>()) || value.get<double>() < 0) {
                    return fail("time_ms must be a number >= 0");
                }
                e.time_ms = value.get<double>();
            } else {
                e.metadata[key] = value;
            }
        }
    }
    // Times must not run backwards in file order.
    std::optional<double> last;
    for (const Entry& e : entries_) {
        if (!e.time_ms) continue;
        if (last && *e.time_ms < *last) {
            return invalidArgument("replay: " + file.string() + ": time_ms of " + e.file.filename().string() +
                                   " is before the frame it follows");
        }
        last = e.time_ms;
    }
    return Done{};
}

void ReplaySource::close() {
    open_ = false;
    video_.reset();
    entries_.clear();
    kept_bytes_ = 0;
    pending_.reset();
}

std::size_t ReplaySource::frameCount() const {
    if (video_) {
        const double n = video_->get(cv::CAP_PROP_FRAME_COUNT);
        return std::isfinite(n) && n > 0 ? static_cast<std::size_t>(n) : 0;
    }
    return entries_.size();
}

std::optional<cv::Mat> ReplaySource::nextImage(SkippedFrames& skipped, nlohmann::json& metadata,
                                               std::optional<double>& time_ms, std::string& vanished) {
    const auto note = [&](const std::string& what) {
        ++counters_.skipped;
        skipped.add(what);
    };
    if (video_) {
        cv::Mat image;
        try {
            if (!video_->read(image) || image.empty()) return std::nullopt;
        } catch (const cv::Exception& e) {
            note(std::string("video frame does not decode: ") + e.what());
            return std::nullopt;
        }
        metadata = {{"frame_index", next_++}};
        cv::Mat gray = toGray8(image);
        if (gray.empty()) note("video frame " + std::to_string(next_ - 1) + " has an unusable pixel type");
        return gray;
    }
    while (next_ < entries_.size()) {
        Entry& e = entries_[next_];
        if (!e.kept.empty()) { // decoded in an earlier pass (cache_bytes)
            ++next_;
            metadata = e.metadata;
            metadata["file"] = e.file.filename().string();
            time_ms = e.time_ms;
            if (e.time_ms) metadata["time_ms"] = *e.time_ms;
            return e.kept;
        }
        auto image = readImageFile(e.file.string(), cv::IMREAD_UNCHANGED);
        if (!image) {
            // Removed since open(): the folder changed, no corrupt frame.
            std::error_code ec;
            if (!fs::exists(e.file, ec) && !ec) {
                vanished = e.file.filename().string();
                return std::nullopt;
            }
            ++next_;
            note("skipped " + e.file.filename().string() + ": " + image.error().message);
            continue;
        }
        ++next_;
        cv::Mat gray = toGray8(*image);
        if (gray.empty()) {
            note("skipped " + e.file.filename().string() + ": not a readable 8- or 16-bit image");
            continue;
        }
        metadata = e.metadata;
        metadata["file"] = e.file.filename().string();
        time_ms = e.time_ms;
        if (e.time_ms) metadata["time_ms"] = *e.time_ms;
        const auto bytes = static_cast<std::uint64_t>(gray.total() * gray.elemSize());
        if (kept_bytes_ + bytes <= options_.cache_bytes) { // never written after: safe to give again
            e.kept = gray;
            kept_bytes_ += bytes;
        }
        return gray;
    }
    return std::nullopt;
}

GrabResult ReplaySource::grab(std::chrono::milliseconds timeout) {
    const auto lost = [](std::string why) {
        GrabResult r;
        r.status = GrabStatus::Lost;
        r.error = std::move(why);
        return r;
    };
    if (!open_) return lost("replay is not open");
    // A folder that went away (removed, renamed, its disk unmounted) is a lost camera, not the end
    // of the replay: the service retries it and reads again when it is back.
    const auto folder_gone = [this] {
        std::error_code ec;
        return !video_ && !fs::is_directory(options_.path, ec);
    };
    if (!pending_) {
        if (folder_gone()) return lost("the folder " + options_.path.string() + " is gone");
        SkippedFrames skipped;
        nlohmann::json metadata;
        std::optional<double> time_ms;
        std::string vanished;
        // Lost, with the frames skipped on the way (counted by the caller all the same).
        const auto lost_after = [&](const std::string& why) {
            GrabResult r = lost(why + (skipped.count == 0 ? "" : "; " + skipped.describe()));
            r.skipped = skipped.count;
            return r;
        };
        std::optional<cv::Mat> image = nextImage(skipped, metadata, time_ms, vanished);
        if (!image && vanished.empty() && options_.loop && pass_frames_ > 0) { // start the next pass
            ++counters_.loops;
            next_ = 0;
            pass_frames_ = 0;
            first_time_ms_.reset();
            if (video_) video_->set(cv::CAP_PROP_POS_FRAMES, 0);
            pass_start_ = last_due_ = clock_.now();
            image = nextImage(skipped, metadata, time_ms, vanished);
        }
        if (!image && folder_gone()) return lost_after("the folder " + options_.path.string() + " is gone");
        if (!vanished.empty())
            return lost_after(vanished + " is gone from " + options_.path.string() + " (the folder changed)");
        // A pass without a single frame is a camera that yields nothing, not the end of a replay.
        if (!image && pass_frames_ == 0)
            return lost_after("no frame of " + options_.path.string() + " can be read (" +
                              (video_ ? "the video gives none" : "none of its images decodes") + ")");
        if (!image || image->empty()) {
            GrabResult r;
            r.status = image ? GrabStatus::Timeout : GrabStatus::EndOfStream; // an unusable video frame: next one
            r.error = skipped.describe();
            r.skipped = skipped.count;
            return r;
        }
        // When it is due: its time since the pass's first timed frame, else a frame period on.
        const auto period = std::chrono::round<SteadyClock::duration>(
            std::chrono::duration<double>(1 / (video_ ? video_fps_ : options_.fps)));
        SteadyClock::time_point due = pass_frames_ == 0 ? pass_start_ : last_due_ + period;
        if (time_ms) {
            if (!first_time_ms_)
                first_time_ms_ = *time_ms - std::chrono::duration<double, std::milli>(due - pass_start_).count();
            due = pass_start_ + std::chrono::round<SteadyClock::duration>(
                                    std::chrono::duration<double, std::milli>(*time_ms - *first_time_ms_));
        }
        last_due_ = due;
        ++pass_frames_;
        GrabResult r;
        r.status = GrabStatus::Ok;
        r.error = skipped.describe();
        r.skipped = skipped.count;
        r.frame.source_id = id();
        r.frame.gray = std::move(*image);
        r.frame.metadata = std::move(metadata);
        pending_ = std::move(r);
        pending_due_ = due;
    }
    const auto now = clock_.now();
    if (options_.real_time) {
        if (pending_due_ > now + timeout) {
            clock_.sleep_until(now + timeout);
            GrabResult r;
            r.status = GrabStatus::Timeout;
            return r;
        }
        if (pending_due_ > now) clock_.sleep_until(pending_due_);
    }
    GrabResult r = std::move(*pending_);
    pending_.reset();
    r.frame.source_sequence = sequence_++;
    r.frame.capture_time = options_.real_time ? pending_due_ : now;
    r.frame.wall_time_ns =
        std::chrono::duration_cast<std::chrono::nanoseconds>(std::chrono::system_clock::now().time_since_epoch())
            .count();
    ++counters_.frames;
    return r;
}

Status ReplaySource::apply(const CameraSettings& s) {
    if (s.width || s.height) return invalidArgument("a replay cannot change its frame size");
    if (s.exposure_us) return invalidArgument("a replay cannot change its exposure");
    if (s.gain || s.gain_db) return invalidArgument("a replay cannot change its gain");
    if (s.fps) {
        ReplayOptions next = options_;
        next.fps = *s.fps;
        if (auto valid = validate(next); !valid) return valid.error();
        options_.fps = next.fps;
    }
    return Done{};
}

CameraSettings ReplaySource::current() const {
    CameraSettings s;
    s.fps = video_ ? video_fps_ : options_.fps;
    return s;
}

} // namespace fima::server
