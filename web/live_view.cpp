#include "web/live_view.hpp"

#include <algorithm>
#include <array>
#include <cmath>

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "core/pose/projection.hpp"
#include "server/camera/camera_list.hpp"
#include "server/pipeline/frame_result_json.hpp"

namespace fima::web {

Expected<int> parseCameraNumber(const std::string* text, std::size_t cameras) {
    const std::size_t n = std::clamp<std::size_t>(cameras, 1, static_cast<std::size_t>(server::kMaxCameras));
    const std::string range = n == 1 ? "this reader runs camera 1 only" : "1 to " + std::to_string(n);
    if (text == nullptr) return 1;
    // A whole decimal number of at most two digits (no sign, no space, no fraction): the rest is
    // refused without being parsed or echoed.
    const bool digits = !text->empty() && text->size() <= 2 &&
                        std::all_of(text->begin(), text->end(), [](char c) { return c >= '0' && c <= '9'; });
    if (!digits) return invalidArgument("camera must be a camera number (" + range + ")");
    const int k = std::stoi(*text);
    if (k < 1 || static_cast<std::size_t>(k) > n)
        return invalidArgument("no camera " + std::to_string(k) + " (" + range + ")");
    return k;
}

namespace {

bool allDigits(const std::string& t, std::size_t most) {
    return !t.empty() && t.size() <= most &&
           std::all_of(t.begin(), t.end(), [](char c) { return c >= '0' && c <= '9'; });
}

std::string widthRule() {
    std::string out = "width must be ";
    for (const int w : kLiveWidths)
        out += std::to_string(w) + ", ";
    return out + "or full (the camera's own)";
}

// How much of region `asked` region `given` shows, 0..1.
double coverage(const cv::Rect& asked, const cv::Rect& given) {
    return asked.area() > 0 ? static_cast<double>((asked & given).area()) / asked.area() : 0;
}

// How far `b` is from what `a` asked for: first how much of the region asked it leaves out, then
// how far its pixels per camera pixel are from those asked (a factor of 2 is 0.7).
double distance(const LiveEncoding& a, const LiveEncoding& b) {
    const auto detail = [](const LiveEncoding& e) {
        return std::max(1, e.width) / static_cast<double>(std::max(1, e.roi.width));
    };
    return 4 * (1 - coverage(a.roi, b.roi)) + std::abs(std::log(detail(a) / detail(b)));
}

} // namespace

Expected<int> parseLiveWidth(const std::string* text) {
    if (text == nullptr) return 0;
    if (*text == "full") return kFullWidth;
    if (!allDigits(*text, 4)) return invalidArgument(widthRule());
    const int w = std::stoi(*text);
    if (std::find(kLiveWidths.begin(), kLiveWidths.end(), w) == kLiveWidths.end()) return invalidArgument(widthRule());
    return w;
}

Expected<int> parseLiveFps(const std::string* text) {
    if (text == nullptr) return 0;
    const std::string rule = "fps must be a whole number 1 to " + std::to_string(kMaxLiveFps);
    if (!allDigits(*text, 2)) return invalidArgument(rule);
    const int f = std::stoi(*text);
    if (f < 1 || f > kMaxLiveFps) return invalidArgument(rule);
    return f;
}

Expected<std::optional<cv::Rect>> parseLiveRoi(const std::string* text) {
    if (text == nullptr) return std::optional<cv::Rect>{};
    const std::string rule = "roi must be x,y,w,h in camera pixels: whole numbers, x and y 0 to " +
                             std::to_string(kMaxRoiCoordinate) + ", w and h " + std::to_string(kMinRoiSide) + " to " +
                             std::to_string(kMaxRoiCoordinate);
    std::array<int, 4> v{};
    std::size_t at = 0;
    for (std::size_t i = 0; i < v.size(); ++i) {
        const std::size_t end = i + 1 < v.size() ? text->find(',', at) : text->size();
        if (end == std::string::npos) return invalidArgument(rule);
        const std::string part = text->substr(at, end - at);
        if (!allDigits(part, 5)) return invalidArgument(rule);
        v[i] = std::stoi(part);
        at = end + 1;
    }
    const bool corner_ok = v[0] <= kMaxRoiCoordinate && v[1] <= kMaxRoiCoordinate;
    const bool size_ok =
        v[2] >= kMinRoiSide && v[3] >= kMinRoiSide && v[2] <= kMaxRoiCoordinate && v[3] <= kMaxRoiCoordinate;
    if (!corner_ok || !size_ok) return invalidArgument(rule);
    return std::optional<cv::Rect>{cv::Rect(v[0], v[1], v[2], v[3])};
}

Expected<LiveViewRequest> parseLiveViewQuery(const std::map<std::string, std::string, std::less<>>& query,
                                             std::size_t cameras) {
    for (const auto& [name, value] : query) {
        if (name != "camera" && name != "width" && name != "fps" && name != "roi")
            return invalidArgument("the live view takes camera, width, fps and roi only");
    }
    const auto get = [&](const char* name) -> const std::string* {
        const auto it = query.find(name);
        return it == query.end() ? nullptr : &it->second;
    };
    LiveViewRequest r;
    auto camera = parseCameraNumber(get("camera"), cameras);
    if (!camera) return camera.error();
    r.camera = *camera;
    auto width = parseLiveWidth(get("width"));
    if (!width) return width.error();
    r.width = *width;
    auto fps = parseLiveFps(get("fps"));
    if (!fps) return fps.error();
    r.fps = *fps;
    auto roi = parseLiveRoi(get("roi"));
    if (!roi) return roi.error();
    r.roi = *roi;
    return r;
}

LiveEncoding resolveEncoding(const LiveViewRequest& request, cv::Size frame, const LiveViewOptions& options) {
    const cv::Rect whole(0, 0, frame.width, frame.height);
    LiveEncoding e;
    e.roi = whole;
    if (request.roi) {
        const cv::Rect clipped = *request.roi & whole;
        if (clipped.width >= kMinRoiSide && clipped.height >= kMinRoiSide) e.roi = clipped;
    }
    const int asked = request.width == kFullWidth ? frame.width
                      : request.width > 0         ? request.width
                                                  : options.stream_width;
    e.width = std::max(1, std::min(asked, e.roi.width));
    return e;
}

std::vector<LiveEncoding> boundEncodings(const std::vector<LiveEncoding>& asked, std::size_t max) {
    struct Kind {
        LiveEncoding encoding;
        std::size_t viewers = 0;
        std::size_t first = 0;
    };
    std::vector<Kind> kinds;
    for (std::size_t i = 0; i < asked.size(); ++i) {
        auto it = std::find_if(kinds.begin(), kinds.end(), [&](const Kind& k) { return k.encoding == asked[i]; });
        if (it == kinds.end()) {
            kinds.push_back({asked[i], 1, i});
        } else {
            it->viewers += 1;
        }
    }
    if (kinds.size() <= max) return asked;
    std::stable_sort(kinds.begin(), kinds.end(), [](const Kind& a, const Kind& b) { return a.viewers > b.viewers; });
    kinds.resize(std::max<std::size_t>(1, max));
    std::vector<LiveEncoding> out;
    out.reserve(asked.size());
    for (const LiveEncoding& a : asked) {
        // Its own when kept (a whole frame at native pixels is no farther than a region of it).
        auto own = std::find_if(kinds.begin(), kinds.end(), [&](const Kind& k) { return k.encoding == a; });
        const Kind* best = own != kinds.end() ? &*own : &kinds.front();
        for (const Kind& k : kinds) {
            if (own != kinds.end()) break;
            if (distance(a, k.encoding) < distance(a, best->encoding)) best = &k;
        }
        out.push_back(best->encoding);
    }
    return out;
}

LiveImage encodeLiveImage(const cv::Mat& gray, const LiveEncoding& encoding, int jpeg_quality) {
    LiveImage out;
    if (gray.empty()) return out;
    const auto t0 = std::chrono::steady_clock::now();
    const cv::Rect roi = encoding.roi & cv::Rect(0, 0, gray.cols, gray.rows);
    const cv::Mat region = roi.area() > 0 ? gray(roi) : gray;
    cv::Mat scaled;
    if (encoding.width > 0 && encoding.width < region.cols) {
        const double scale = static_cast<double>(encoding.width) / region.cols;
        const int h = std::max(1, static_cast<int>(std::lround(region.rows * scale)));
        cv::resize(region, scaled, cv::Size(encoding.width, h), 0, 0, cv::INTER_AREA);
    } else {
        scaled = region; // a region is sent at native pixels
    }
    out.width = scaled.cols;
    out.height = scaled.rows;
    cv::imencode(".jpg", scaled, out.jpeg, {cv::IMWRITE_JPEG_QUALITY, jpeg_quality});
    out.encode_ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
    return out;
}

void addEncodingCost(std::vector<LiveEncodingCost>& costs, int jpeg_width, int jpeg_height, double encode_ms,
                     double bytes, std::size_t keep) {
    auto it = std::find_if(costs.begin(), costs.end(), [&](const LiveEncodingCost& c) {
        return c.jpeg_width == jpeg_width && c.jpeg_height == jpeg_height;
    });
    LiveEncodingCost c{jpeg_width, jpeg_height, encode_ms, bytes, 0};
    if (it != costs.end()) {
        const std::uint64_t samples = it->samples;
        if (samples > 1) {
            // The mean of the first few, then a moving average of about the last 20. (The first of
            // a size is not among them: it pays for the scaler's and the encoder's set-up.)
            c = *it;
            const double w = 1.0 / static_cast<double>(std::min<std::uint64_t>(samples, 20));
            c.encode_ms += w * (encode_ms - c.encode_ms);
            c.bytes += w * (bytes - c.bytes);
        }
        c.samples = samples;
        costs.erase(it);
    }
    c.samples += 1;
    costs.push_back(c); // the latest measured last
    if (costs.size() > keep)
        costs.erase(costs.begin(), costs.begin() + static_cast<std::ptrdiff_t>(costs.size() - keep));
}

LiveView::LiveView(server::ResultBus& bus, LiveViewOptions options, std::vector<std::string> cameras)
    : bus_(bus), cameras_(std::move(cameras)), options_(options) {}

LiveView::~LiveView() { stop(); }

void LiveView::start() {
    if (thread_.joinable()) return;
    stopping_ = false;
    {
        // Two results per camera, of the cameras watched (none yet: nothing is queued for nobody).
        const std::lock_guard lock(mutex_);
        watched_ = server::CameraSet::fromBits(0);
        feed_ = bus_.subscribe(2 * cameraCount(), {}, server::Pixels::Keep, watched_);
        watchLocked();
    }
    thread_ = std::thread([this] { run(); });
}

void LiveView::stop() {
    stopping_ = true;
    std::shared_ptr<server::Subscription> feed;
    {
        const std::lock_guard lock(mutex_);
        feed = feed_;
    }
    if (feed) feed->close();
    if (thread_.joinable()) thread_.join();
}

void LiveView::addViewer(const std::shared_ptr<LiveViewer>& viewer, const LiveViewRequest& request) {
    const std::lock_guard lock(mutex_);
    viewers_.push_back({viewer, request, -1});
    watchLocked();
}

void LiveView::watchLocked() {
    std::uint32_t bits = 0;
    for (const Watcher& w : viewers_) {
        if (!w.viewer.expired()) bits |= server::CameraSet::only(w.request.camera).bits();
    }
    const auto watched = server::CameraSet::fromBits(bits);
    if (!feed_ || watched == watched_) return; // before start(): it subscribes with them
    feed_->setCameras(watched);
    watched_ = watched;
}

void LiveView::setOptions(LiveViewOptions options) {
    options.stream_fps = std::clamp(options.stream_fps, 0.1, 60.0);
    options.stream_width = std::clamp(options.stream_width, 64, 4096);
    options.jpeg_quality = std::clamp(options.jpeg_quality, 1, 100);
    const std::lock_guard lock(mutex_);
    options_ = options;
}

LiveViewOptions LiveView::options() const {
    const std::lock_guard lock(mutex_);
    return options_;
}

LiveViewStats LiveView::stats() const {
    LiveViewStats s;
    s.messages = messages_;
    const std::lock_guard lock(mutex_);
    s.bus_dropped = feed_ ? feed_->dropped() : 0;
    s.viewers = static_cast<std::size_t>(
        std::count_if(viewers_.begin(), viewers_.end(), [](const Watcher& w) { return !w.viewer.expired(); }));
    s.watched = watched_;
    return s;
}

std::vector<LiveView::Delivery> LiveView::due(int camera, cv::Size frame, std::chrono::steady_clock::time_point now,
                                              LiveViewOptions& options) {
    std::vector<Delivery> out;
    const std::lock_guard lock(mutex_);
    options = options_;
    const std::size_t before = viewers_.size();
    std::erase_if(viewers_, [](const Watcher& w) { return w.viewer.expired(); });
    if (viewers_.size() != before) watchLocked(); // a camera nobody watches any more is not taken
    // The encodings of every viewer of the camera, due or not: which are kept does not flicker
    // with the viewers' rates.
    std::vector<Watcher*> watching;
    std::vector<LiveEncoding> asked;
    for (Watcher& w : viewers_) {
        if (w.request.camera != camera) continue;
        watching.push_back(&w);
        asked.push_back(resolveEncoding(w.request, frame, options_));
    }
    const auto given = boundEncodings(asked, kMaxLiveEncodings);
    const auto since = std::chrono::duration<double>(now.time_since_epoch()).count();
    for (std::size_t i = 0; i < watching.size(); ++i) {
        Watcher& w = *watching[i];
        const double fps =
            w.request.fps > 0 ? std::min<double>(w.request.fps, options_.stream_fps) : options_.stream_fps;
        // Ticks of the viewer's rate on one clock: viewers of one rate are due on the same frame
        // (and share its encodings), a slower rate's ticks among a faster's where they divide.
        const auto tick = static_cast<std::int64_t>(std::floor(since * fps));
        if (tick == w.last_tick) continue;
        auto v = w.viewer.lock();
        if (!v) continue;
        w.last_tick = tick;
        out.push_back({std::move(v), given[i]});
    }
    return out;
}

nlohmann::json intrinsicsJson(const pose::CameraIntrinsics& camera, double pattern_size_mm) {
    nlohmann::json k = nlohmann::json::array();
    for (int r = 0; r < 3; ++r)
        k.push_back({camera.matrix(r, 0), camera.matrix(r, 1), camera.matrix(r, 2)});
    return {{"camera_matrix", k}, {"distortion", camera.distortion}, {"pattern_size_mm", pattern_size_mm}};
}

std::optional<nlohmann::json> poseAxesPx(const pose::PoseEstimate& estimate, const pose::CameraIntrinsics& camera,
                                         double pattern_size_mm) {
    if (!estimate.valid() || !(pattern_size_mm > 0)) return std::nullopt;
    const double l = pattern_size_mm / 2;
    const std::vector<cv::Point3d> object{{0, 0, 0}, {l, 0, 0}, {0, l, 0}, {0, 0, l}};
    pose::Projection p;
    pose::projectPose(object, camera, estimate.camera_from_target, false, p);
    // An end behind the camera (or at it) has no image: no axes rather than wild lines.
    for (const auto& pt : object) {
        if (estimate.camera_from_target.apply(cv::Vec3d(pt.x, pt.y, pt.z))[2] <= 1e-6) return std::nullopt;
    }
    nlohmann::json out = nlohmann::json::object();
    const char* names[] = {"origin", "x", "y", "z"};
    for (std::size_t i = 0; i < object.size(); ++i) {
        if (!std::isfinite(p.pixels[i].x) || !std::isfinite(p.pixels[i].y)) return std::nullopt;
        out[names[i]] = {p.pixels[i].x, p.pixels[i].y};
    }
    return out;
}

std::string LiveView::encode(const server::FrameResult& result, const LiveViewOptions& options) {
    const cv::Mat& gray = result.frame.gray;
    const LiveEncoding e = resolveEncoding({}, gray.size(), options);
    return compose(result, encodeLiveImage(gray, e, options.jpeg_quality), e, nlohmann::json::object());
}

std::string LiveView::compose(const server::FrameResult& result, const LiveImage& image, const LiveEncoding& encoding,
                              nlohmann::json about) {
    nlohmann::json meta = server::frameResultJson(result);
    meta["camera_number"] = result.camera_number;
    meta["camera_name"] = result.stream;
    const cv::Mat& gray = result.frame.gray;
    const cv::Rect r = gray.empty() ? cv::Rect() : encoding.roi;
    // "roi": the part of the frame the JPEG shows; corners are in camera pixels, the JPEG's pixel
    // of (u, v) is ((u - x) * jpeg_width / w, (v - y) * jpeg_height / h).
    meta["image"] = {{"width", gray.cols},
                     {"height", gray.rows},
                     {"jpeg_width", image.width},
                     {"jpeg_height", image.height},
                     {"roi", {r.x, r.y, r.width, r.height}}};
    meta["encoding"] = std::move(about);
    meta["encoding"]["encode_ms"] = image.encode_ms;
    meta["encoding"]["jpeg_bytes"] = image.jpeg.size();
    // The intrinsics this frame was posed with, and each valid pose's axes projected through
    // them (lens distortion included): the browser draws the lines, it does not project.
    if (result.camera) {
        meta["camera"] = intrinsicsJson(*result.camera, result.pattern_size_mm);
        auto& poses = meta["poses"];
        for (std::size_t i = 0; i < result.poses.size() && i < poses.size(); ++i) {
            if (auto axes = poseAxesPx(result.poses[i].pose, *result.camera, result.pattern_size_mm))
                poses[i]["axes_px"] = std::move(*axes);
        }
    } else {
        meta["camera"] = nullptr;
    }
    const std::string text = meta.dump(-1, ' ', false, nlohmann::json::error_handler_t::replace);
    std::string message;
    message.reserve(4 + text.size() + image.jpeg.size());
    const auto n = static_cast<std::uint32_t>(text.size());
    message += static_cast<char>((n >> 24) & 0xff);
    message += static_cast<char>((n >> 16) & 0xff);
    message += static_cast<char>((n >> 8) & 0xff);
    message += static_cast<char>(n & 0xff);
    message += text;
    message.append(reinterpret_cast<const char*>(image.jpeg.data()), image.jpeg.size());
    return message;
}

void LiveView::run() {
    std::shared_ptr<server::Subscription> feed;
    {
        const std::lock_guard lock(mutex_);
        feed = feed_;
    }
    while (!stopping_) {
        server::ResultPtr result = feed->pop(std::chrono::milliseconds(200));
        if (!result) continue;
        const int camera = result->camera_number;
        if (camera < 1 || camera > server::kMaxCameras) continue;
        LiveViewOptions o;
        auto deliveries = due(camera, result->frame.gray.size(), std::chrono::steady_clock::now(), o);
        if (deliveries.empty()) continue;
        auto& costs = costs_[static_cast<std::size_t>(camera - 1)];
        std::vector<LiveEncoding> made;
        for (const Delivery& d : deliveries) {
            if (std::find(made.begin(), made.end(), d.encoding) == made.end()) made.push_back(d.encoding);
        }
        // Once per encoding, for all its viewers due.
        for (const LiveEncoding& e : made) {
            LiveImage image = encodeLiveImage(result->frame.gray, e, o.jpeg_quality);
            nlohmann::json cost = nlohmann::json::array();
            for (const auto& c : costs) {
                cost.push_back({{"jpeg_width", c.jpeg_width},
                                {"jpeg_height", c.jpeg_height},
                                {"encode_ms", c.encode_ms},
                                {"bytes", c.bytes}});
            }
            nlohmann::json about = {{"max_fps", o.stream_fps},
                                    {"default_width", o.stream_width},
                                    {"encodings", made.size()},
                                    {"max_encodings", kMaxLiveEncodings},
                                    {"costs", std::move(cost)}};
            auto message = std::make_shared<const std::string>(compose(*result, image, e, std::move(about)));
            addEncodingCost(costs, image.width, image.height, image.encode_ms, static_cast<double>(message->size()));
            messages_ += 1;
            for (const auto& d : deliveries) {
                if (d.encoding == e) d.viewer->deliver(message);
            }
        }
    }
}

} // namespace fima::web
