// The live view's broadcaster: camera frames as JPEG, with the detection overlay's data, to every
// browser watching (docs/http-api.md, "Live view").
//
// Each viewer watches one camera (1..N, docs/server.md "Several cameras") at its own size, rate and
// region (LiveViewRequest: the socket's `width`, `fps`, `roi`). The broadcaster has its own thread,
// which takes results from its own bounded queue on the ResultBus (two results per camera the
// reader runs: when it is busy the bus drops its oldest, never the pipeline's), of the cameras
// someone watches only (the subscription's cameras follow the viewers). For each result it finds
// the viewers due (each at its own 1/fps, on ticks of a common clock so that viewers of one rate
// are due on the same frame), crops and scales the frame once per distinct encoding asked for and
// hands the same message to every viewer of it. A camera has at most kMaxLiveEncodings distinct
// encodings at a time (boundEncodings: the most watched kept, the others given the nearest of
// those), so however many viewers, one frame costs at most that many JPEG encodes. Each viewer
// keeps at most its own small queue (the WebSocket session's, see http_server.hpp): a slow viewer
// drops its oldest message, counted, and never slows another viewer, this thread or the pipeline.
//
// A message is binary: 4 bytes big-endian length N, N bytes of JSON (the frame result as
// frameResultJson gives it, plus "camera_number" (1..N) and "camera_name" (the camera's name, its
// pipeline stream), "image": {width, height, jpeg_width, jpeg_height, roi}, "camera":
// the intrinsics the pipeline posed that frame with ({camera_matrix, distortion,
// pattern_size_mm}, null without intrinsics), and in each valid pose "axes_px": {origin, x, y,
// z}, the pattern frame's origin and the ends of its axes, half the pattern side long, projected
// through those intrinsics with their distortion, in camera pixels), "encoding": what the JPEG is
// (region, size) and what this camera's encodings have cost (docs/http-api.md), then the JPEG.
// Thread-safety: thread-safe. start/stop from one thread; addViewer/setOptions/stats from any.
#pragma once

#include <algorithm>
#include <array>
#include <atomic>
#include <chrono>
#include <cstdint>
#include <functional>
#include <map>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <thread>
#include <vector>

#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>

#include "core/common/expected.hpp"
#include "core/pose/pose.hpp"
#include "server/camera/camera_list.hpp"
#include "server/pipeline/result_bus.hpp"

namespace fima::web {

// The live view's "camera": the intrinsics matrix, the distortion and the pattern side.
[[nodiscard]] nlohmann::json intrinsicsJson(const pose::CameraIntrinsics& camera, double pattern_size_mm);
// A valid pose's axes in camera pixels, {origin, x, y, z} as [u, v]; nothing for an invalid pose
// or one that puts an axis end behind the camera.
[[nodiscard]] std::optional<nlohmann::json> poseAxesPx(const pose::PoseEstimate& estimate,
                                                       const pose::CameraIntrinsics& camera, double pattern_size_mm);

// The camera number a request names (the live view's and the latest result's `camera` query
// parameter, docs/http-api.md): `text` a whole decimal number 1..`cameras`; null (no parameter):
// camera 1. Errors (invalid argument, the message saying what is taken): anything else.
[[nodiscard]] Expected<int> parseCameraNumber(const std::string* text, std::size_t cameras);

struct LiveViewOptions {
    double stream_fps = 10; // messages per second at most, and a viewer's default (web.stream_fps)
    int stream_width = 640; // a viewer's default JPEG width in px, height in proportion (web.stream_width)
    int jpeg_quality = 75;  // 1..100 (web.jpeg_quality)
};

// The JPEG widths a viewer may ask for (besides "full", the camera's own), and the rates.
inline constexpr std::array<int, 6> kLiveWidths{320, 480, 640, 960, 1280, 1920};
inline constexpr int kFullWidth = -1;
inline constexpr int kMaxLiveFps = 30;
// The smallest and largest side of a region a viewer may ask for, in camera pixels.
inline constexpr int kMinRoiSide = 16;
inline constexpr int kMaxRoiCoordinate = 16384;
// The distinct encodings (size, region) of one camera's frame at most (boundEncodings).
inline constexpr std::size_t kMaxLiveEncodings = 3;

// What one viewer asks for: the live view's query parameters (docs/http-api.md, "Live view").
struct LiveViewRequest {
    int camera = 1;
    int width = 0;               // 0: web.stream_width; kFullWidth: the camera's own; else one of kLiveWidths
    int fps = 0;                 // 0: web.stream_fps; else 1..kMaxLiveFps (web.stream_fps at most)
    std::optional<cv::Rect> roi; // the region shown, in camera pixels; none: the whole frame
};

// Each parameter's rule; null: not given. Errors (invalid argument) say what is taken, without
// echoing what was sent.
[[nodiscard]] Expected<int> parseLiveWidth(const std::string* text);
[[nodiscard]] Expected<int> parseLiveFps(const std::string* text);
[[nodiscard]] Expected<std::optional<cv::Rect>> parseLiveRoi(const std::string* text);
// A live view's whole query (camera, width, fps, roi; any other parameter is refused).
[[nodiscard]] Expected<LiveViewRequest> parseLiveViewQuery(const std::map<std::string, std::string, std::less<>>& query,
                                                           std::size_t cameras);

// One encoding of a frame: the region cropped (camera pixels, inside the frame) and the JPEG's width.
struct LiveEncoding {
    cv::Rect roi;
    int width = 0;
    bool operator==(const LiveEncoding&) const = default;
};

// The encoding `request` gets for a frame of `frame` size: its region clipped to the frame (the
// whole frame without one, or when what is left is under kMinRoiSide), its width (stream_width by
// default, the frame's for "full") at most the region's: a region is sent at native pixels unless
// it is wider than the width asked for.
[[nodiscard]] LiveEncoding resolveEncoding(const LiveViewRequest& request, cv::Size frame,
                                           const LiveViewOptions& options);
// The encoding each of `asked` gets when at most `max` distinct ones are made: the `max` asked by
// the most viewers (the first asked first among equals) as asked, every other viewer the nearest
// of those (the one that shows most of the region it asked for, then the nearest in pixels per
// camera pixel).
[[nodiscard]] std::vector<LiveEncoding> boundEncodings(const std::vector<LiveEncoding>& asked, std::size_t max);

// One encoding's JPEG and what it took.
struct LiveImage {
    std::vector<unsigned char> jpeg;
    int width = 0;
    int height = 0;
    double encode_ms = 0; // crop, scale and encode, on this thread
};
[[nodiscard]] LiveImage encodeLiveImage(const cv::Mat& gray, const LiveEncoding& encoding, int jpeg_quality);

// What an encoding of one JPEG size has cost on average (the broadcaster's own measure).
struct LiveEncodingCost {
    int jpeg_width = 0;
    int jpeg_height = 0;
    double encode_ms = 0; // per message
    double bytes = 0;     // per message, JSON and JPEG
    std::uint64_t samples = 0;
};
// `costs` with one more measure of its size (a moving average), at most `keep` sizes (the oldest
// measured forgotten).
void addEncodingCost(std::vector<LiveEncodingCost>& costs, int jpeg_width, int jpeg_height, double encode_ms,
                     double bytes, std::size_t keep = 8);

// A receiver of live-view messages (a WebSocket session). deliver() must not block.
class LiveViewer {
  public:
    LiveViewer() = default;
    virtual ~LiveViewer() = default;
    LiveViewer(const LiveViewer&) = delete;
    LiveViewer& operator=(const LiveViewer&) = delete;
    LiveViewer(LiveViewer&&) = delete;
    LiveViewer& operator=(LiveViewer&&) = delete;
    virtual void deliver(std::shared_ptr<const std::string> message) = 0;
};

struct LiveViewStats {
    std::uint64_t messages = 0;    // messages made (each sent to every viewer)
    std::uint64_t bus_dropped = 0; // results the broadcaster's bus queue lost while it was busy
    std::size_t viewers = 0;
    server::CameraSet watched = server::CameraSet::fromBits(0); // the cameras its subscription takes
};

class LiveView {
  public:
    // `cameras`: every camera's name, camera 1 first (empty: one camera).
    LiveView(server::ResultBus& bus, LiveViewOptions options, std::vector<std::string> cameras = {});
    ~LiveView(); // stop()
    LiveView(const LiveView&) = delete;
    LiveView& operator=(const LiveView&) = delete;
    LiveView(LiveView&&) = delete;
    LiveView& operator=(LiveView&&) = delete;

    void start();
    void stop();
    // The viewer gets the messages of camera `request.camera` (1..cameraCount(); the caller checked
    // it, parseLiveViewQuery) at its size, rate and region from now on, until it is destroyed (held
    // weakly).
    void addViewer(const std::shared_ptr<LiveViewer>& viewer, const LiveViewRequest& request);
    void addViewer(const std::shared_ptr<LiveViewer>& viewer, int camera = 1) {
        LiveViewRequest r;
        r.camera = camera;
        addViewer(viewer, r);
    }
    // How many cameras the reader runs (at least 1), and their names (camera 1 first; may be empty).
    [[nodiscard]] std::size_t cameraCount() const { return std::max<std::size_t>(1, cameras_.size()); }
    [[nodiscard]] const std::vector<std::string>& cameras() const { return cameras_; }
    void setOptions(LiveViewOptions options);
    [[nodiscard]] LiveViewOptions options() const;
    [[nodiscard]] LiveViewStats stats() const;

    // The message for `result` at the default size (public for tests).
    [[nodiscard]] static std::string encode(const server::FrameResult& result, const LiveViewOptions& options);
    // The message for `result` with `image` of `encoding`; `about` is its "encoding" object (the
    // image's encode time and JPEG size added).
    [[nodiscard]] static std::string compose(const server::FrameResult& result, const LiveImage& image,
                                             const LiveEncoding& encoding, nlohmann::json about);

  private:
    struct Watcher {
        std::weak_ptr<LiveViewer> viewer;
        LiveViewRequest request;
        std::int64_t last_tick = -1; // the tick of its rate it last got a message in
    };
    struct Delivery {
        std::shared_ptr<LiveViewer> viewer;
        LiveEncoding encoding;
    };

    void run();
    // The viewers of `camera` due a message of a frame of `frame` size at `now`, each with its
    // encoding (bounded); expired viewers forgotten, the subscription's cameras updated.
    [[nodiscard]] std::vector<Delivery> due(int camera, cv::Size frame, std::chrono::steady_clock::time_point now,
                                            LiveViewOptions& options);
    // The cameras the live viewers watch, and the subscription set to them. Under mutex_.
    void watchLocked();

    server::ResultBus& bus_;
    const std::vector<std::string> cameras_;
    mutable std::mutex mutex_; // guards feed_, options_, viewers_ and watched_
    std::shared_ptr<server::Subscription> feed_;
    LiveViewOptions options_;
    std::vector<Watcher> viewers_;
    server::CameraSet watched_ = server::CameraSet::fromBits(0);
    std::atomic<bool> stopping_{false};
    std::atomic<std::uint64_t> messages_{0};
    // Each camera's measured costs by JPEG size (the run thread's only).
    std::array<std::vector<LiveEncodingCost>, server::kMaxCameras> costs_;
    std::thread thread_;
};

} // namespace fima::web
