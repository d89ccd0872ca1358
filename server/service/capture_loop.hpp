// The capture thread (`fima-capture`, docs/architecture.md §4): reads the camera and hands each
// frame on; reopens a lost camera once a second; applies the settings the web UI stores that apply
// live and the camera formats it asks for; runs the exposure loop on the newest result; switches
// the fill light as Modbus says; counts the frames the camera skips and names them in a warning at
// once, then at most one every 10 s. A finite replay at its end either finishes (no more results:
// not ready, no fault) or, with `exit_at_end`, ends the loop.
// Threads: start() starts the capture thread, stop() joins it. Every hook but `log` is called on
// the capture thread (`log` also on the caller's, from open()).
// Thread-safety: open(), imageSize() before start(), start() and stop() are the owner's; the
// observers, queueSettings(), changeFormat() and setLightOn() are thread-safe. The camera and its
// CaptureControl belong to the capture thread once started.
#pragma once

#include <atomic>
#include <chrono>
#include <cstdint>
#include <deque>
#include <functional>
#include <future>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <thread>

#include <nlohmann/json.hpp>
#include <opencv2/core/types.hpp>

#include "core/common/expected.hpp"
#include "server/camera/frame_source.hpp"
#include "server/light/capture_control.hpp"
#include "server/light/fill_light.hpp"
#include "server/pipeline/result_bus.hpp"
#include "server/store/store.hpp"
#include "server/supervision/liveness_monitor.hpp"

namespace fima::server {

struct CaptureLoopOptions {
    // The source is a replay: it keeps its recorded format and takes no live settings, and a grab
    // that times out is its wait for a frame's recorded time (progress for the watchdog).
    bool replay = false;
    bool exit_at_end = false; // a replay's end ends the loop (hook `ended`) instead of finishing
    std::chrono::milliseconds grab_timeout{200};
    std::chrono::milliseconds reopen_interval{1000}; // a lost camera is opened again this often
    std::chrono::milliseconds skip_report_interval{10000};
    std::chrono::milliseconds format_timeout{20000}; // changeFormat() waits this long at most
};

struct CaptureLoopHooks {
    std::function<void(Frame)> submit;        // a frame read (to the pipeline)
    std::function<void()> drain;              // returns once every frame submitted has its result
    std::function<ResultPtr()> newest_result; // for the exposure loop; may return null
    std::function<void()> flags_changed;      // cameraOk() or finished() changed
    // The camera's format may have changed (opened again, a new format applied): the intrinsics.
    std::function<void()> format_changed;
    std::function<void(const SettingMap&)> settings_applied; // after the live settings, with them all
    std::function<void()> each_round;                        // at the top of every round (the service's own work)
    std::function<void()> ended;                             // exit_at_end: the replay ended, the loop returns
    std::function<void()> frames_skipped;                    // skippedFrames() moved
    std::function<void(EventLevel, const std::string& source, const std::string& message)> log;
};

struct CaptureFormat {
    int width = 0;
    int height = 0;
    double fps = 0;
};

class CaptureLoop {
  public:
    // `light` is borrowed (may be null) and must outlive it.
    CaptureLoop(std::unique_ptr<FrameSource> source, FillLight* light, CaptureLoopOptions options,
                CaptureLoopHooks hooks);
    ~CaptureLoop();
    CaptureLoop(const CaptureLoop&) = delete;
    CaptureLoop& operator=(const CaptureLoop&) = delete;
    CaptureLoop(CaptureLoop&&) = delete;
    CaptureLoop& operator=(CaptureLoop&&) = delete;

    // The first open, and for a camera that takes them (not a replay) the stored camera and light
    // settings; a part refused is logged, the rest applies. A camera that does not open is no
    // error: the capture thread retries it (cameraOk() false, problem() says why).
    void open(const CaptureSettings& settings);
    void start();
    // Joins the capture thread and closes the camera; formats still asked for are refused.
    void stop();

    // Stored settings that apply live (CaptureControl::apply), taken between two grabs.
    void queueSettings(const SettingMap& changed);
    // A new format, applied on the capture thread while the caller waits (up to format_timeout):
    // the camera restarts streaming with it, or refuses it and keeps the old one (the error). A
    // note when it does not apply (a replay keeps its recorded size; the capture has ended).
    [[nodiscard]] Expected<std::string> changeFormat(int width, int height, double fps);
    void setLightOn(bool on); // the Modbus light switch: off wins over light.mode

    // The camera's image size now, from the device or the format asked: the capture thread's
    // (a hook), or the owner's before start().
    [[nodiscard]] std::optional<cv::Size> imageSize() const;

    [[nodiscard]] const std::string& id() const { return id_; } // the source's, fixed
    [[nodiscard]] bool cameraOk() const { return camera_ok_; }
    [[nodiscard]] bool finished() const { return finished_; } // a replay reached its end
    [[nodiscard]] CaptureState state() const;
    [[nodiscard]] bool lightOn() const { return light_on_; }
    [[nodiscard]] bool controlled() const { return controlled_; } // it sets exposure and light
    // The exposure loop's last decision was at its limit (or there is no loop): the image monitor's
    // evidence that a dark image is not the exposure's to fix.
    [[nodiscard]] bool exposureAtLimit() const { return !controlled_ || exposure_at_limit_; }
    [[nodiscard]] double exposureUs() const { return exposure_us_; }
    // The fill light's brightness last applied, 0..1; none without a light it drives (a replay).
    [[nodiscard]] std::optional<double> lightBrightness() const {
        const double b = brightness_;
        return b >= 0 ? std::optional<double>(b) : std::nullopt;
    }
    [[nodiscard]] CaptureFormat format() const; // the camera's format (the last one it took)
    [[nodiscard]] cv::Size frameSize() const;   // the last frame's
    [[nodiscard]] std::uint64_t skippedFrames() const { return skipped_frames_; }
    [[nodiscard]] std::string problem() const;        // why the camera was lost (the last error)
    [[nodiscard]] nlohmann::json lastSkipped() const; // {"time_ms", "what"} of the last skip, or null
    // The watchdog's view: the loop's last round, and the camera's last frame (or a replay's wait).
    [[nodiscard]] std::chrono::steady_clock::time_point heartbeat() const;
    [[nodiscard]] std::chrono::steady_clock::time_point lastFrame() const;

  private:
    struct FormatRequest {
        CaptureFormat format;
        std::promise<Status> done;
        std::atomic<bool> abandoned{false}; // the asker stopped waiting: not applied
    };

    void run();
    void applyLiveSettings();
    void serveFormatRequests();
    void endFormatRequests();
    void formatChanged();
    void recordFormat(); // the format atomics from the camera
    void setCameraOk(bool ok);
    void setProblem(const std::string& problem);
    void noteSkipped(const GrabResult& g);
    void reportSkipped();
    void log(EventLevel level, const std::string& message) const;

    std::unique_ptr<FrameSource> source_;
    FillLight* light_;
    CaptureLoopOptions options_;
    CaptureLoopHooks hooks_;
    std::string id_;
    // The camera's live settings and the exposure loop (a camera that takes them: not a replay).
    std::unique_ptr<CaptureControl> control_;
    std::atomic<bool> controlled_{false};
    std::thread thread_;
    std::atomic<bool> stopping_{false};
    std::atomic<bool> camera_ok_{false};
    std::atomic<bool> finished_{false};
    std::atomic<bool> light_on_{true};
    std::atomic<bool> exposure_at_limit_{true};
    std::atomic<double> exposure_us_{0};
    std::atomic<double> brightness_{-1}; // -1: none
    std::atomic<int> format_width_{0}, format_height_{0}, frame_width_{0}, frame_height_{0};
    std::atomic<double> format_fps_{0};
    std::atomic<std::int64_t> heartbeat_ns_{0}, last_frame_ns_{0}; // steady clock
    std::atomic<std::uint64_t> skipped_frames_{0};
    // Capture thread: skipped since the last warning, the last of them named, the last warning.
    std::uint64_t skips_unreported_ = 0;
    std::string skip_unreported_;
    std::optional<std::chrono::steady_clock::time_point> skips_reported_at_;
    // Guards settings_, requests_, ended_ (other threads -> the capture thread).
    std::mutex queue_mutex_;
    SettingMap settings_;
    std::deque<std::shared_ptr<FormatRequest>> requests_;
    bool ended_ = false;
    mutable std::mutex problem_mutex_; // guards problem_, last_skipped_
    std::string problem_;
    nlohmann::json last_skipped_;
};

} // namespace fima::server
