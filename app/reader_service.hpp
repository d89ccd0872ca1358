// The reader appliance's wiring (`fima serve`): the one place that knows every server part.
//
//   FrameSource --capture thread--> FramePipeline --> ResultBus --+--> Modbus image (ModbusServer)
//   (sim | replay | V4L2)            (workers)                    +--> StreamServer sessions
//   FillLight <-- exposure control (capture thread) <-------------+--> FrameRecorder (its thread)
//   Store: settings, calibration, events, counters
//
// Threads: the caller's thread runs the io_context (stream sessions, the Modbus image's updates,
// timers, signals); the capture thread reads the camera, submits frames and runs the exposure
// loop; the pipeline, the Modbus listener and the recorder own theirs; the registry watcher's
// short-lived thread computes each newly loaded registry's Data Matrix symbols. stop() joins them all in
// order: the camera first (no new frames), then the pipeline (drained: every frame taken is
// published), then the listeners, then the store. The stream's sessions end after stop(), on the
// io_context: each subscriber is sent every result queued for it, then ShuttingDown.
// Thread-safety: thread-bound to the thread that runs the io_context (start/stop from it).
#pragma once

#include <atomic>
#include <chrono>
#include <deque>
#include <filesystem>
#include <future>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <thread>

#include <boost/asio/io_context.hpp>
#include <boost/asio/steady_timer.hpp>
#include <nlohmann/json.hpp>

#include "core/common/expected.hpp"
#include "core/sim/scene.hpp"
#include "server/camera/frame_source.hpp"
#include "server/camera/simulated_camera.hpp"
#include "server/light/capture_control.hpp"
#include "server/light/fill_light.hpp"
#include "server/net/modbus_server.hpp"
#include "server/net/stream_server.hpp"
#include "server/pipeline/degraded_image.hpp"
#include "server/pipeline/frame_pipeline.hpp"
#include "server/pipeline/frame_recorder.hpp"
#include "server/pipeline/result_bus.hpp"
#include "server/service/housekeeping.hpp"
#include "server/service/registry_watcher.hpp"
#include "server/service/watchdog.hpp"
#include "server/store/event_retention.hpp"
#include "server/store/settings.hpp"
#include "server/store/store.hpp"
#include "server/supervision/clock_sync.hpp"
#include "server/supervision/liveness_monitor.hpp"
#include "server/supervision/systemd_notifier.hpp"

namespace fima::app {

class WebUi;

// What the command line may say; each empty field falls back to the stored setting.
struct ServeOptions {
    std::string db = "fima.db";
    std::optional<std::string> camera; // "sim", a V4L2 device, or a replay folder / video file
    std::optional<std::string> bind;   // every listener's address
    std::optional<int> web_port, modbus_port, stream_port;
    int workers = 0;                         // 0: one per core
    std::optional<std::string> recordings;   // folder; empty: no recorder
    std::chrono::seconds status_interval{5}; // the status line in the log
    std::optional<double> run_for_s;         // stop after this long (tests, demos)
    bool replay_real_time = true;
    bool exit_at_end = false;     // a finite replay ends the service
    bool replay_loop = false;     // a replay starts again at its end
    bool read_only_store = false; // --read-only-store: the store is read, never written (docs/store.md §9)
};

class ReaderService { // NOLINT(clang-analyzer-optin.performance.Padding): grouped by role, one instance per process
  public:
    ReaderService(boost::asio::io_context& io, ServeOptions options);
    ~ReaderService();
    ReaderService(const ReaderService&) = delete;
    ReaderService& operator=(const ReaderService&) = delete;
    ReaderService(ReaderService&&) = delete;
    ReaderService& operator=(ReaderService&&) = delete;

    // Opens the store, the camera and every listener. Errors name what failed and why (a store
    // that cannot be opened, a port in use, a camera that cannot be opened is not an error: the
    // service starts and keeps retrying it, with the fault bit set).
    [[nodiscard]] Status start();
    void stop();

    [[nodiscard]] int modbusPort() const; // the bound ports (a port option of 0: any free one)
    [[nodiscard]] int streamPort() const;
    [[nodiscard]] int webPort() const;
    // After stop(): stream sessions still sending their last results or ShuttingDown (run the
    // io_context until 0, within a deadline).
    [[nodiscard]] std::size_t streamSessionsAlive() const;
    // Every result of the pipeline, for in-process consumers (the web UI's live view, benchmarks):
    // subscribe with a bounded queue; thread-safe.
    [[nodiscard]] server::ResultBus& results() { return bus_; }

  private:
    Status openCamera();
    void captureLoop();
    void feedModbus();
    // The Modbus status word's ready and fault bits and the light, from camera_ok_ and
    // the store fault (any thread: the image has its own mutex); on every change of either, not only
    // with the next result (a lost camera sends none).
    void publishFlags();
    void setCameraOk(bool ok);
    // Capture thread: frames a grab skipped (corrupt, truncated) counted, and named in a warning
    // event at once, then at most one every 10 s for those after (reportSkipped(), each round).
    void noteSkipped(const server::GrabResult& g);
    void reportSkipped();
    [[nodiscard]] server::CaptureState captureState() const;
    void scheduleStatus();
    // Under systemd (docs/deploy.md): READY=1 once serving, then every tick a WATCHDOG=1 ping
    // while the LivenessMonitor says the capture loop and the pipeline make progress.
    void startWatchdog();
    void scheduleWatchdog(std::chrono::milliseconds tick);
    // Every counters.flush_interval_s: housekeeping_'s counters flush; every hour (and at start):
    // its event retention.
    void scheduleHousekeeping();
    // Every second: the store's condition (housekeeping_), and the marker registry loaded again
    // when it changed (registry_).
    void watchRegistry();
    // The web UI (app/web_ui.hpp): its status hook, and stored settings that apply live, handed
    // to the capture thread (which owns the camera and the light).
    Status startWeb(const std::string& bind, int port);
    [[nodiscard]] nlohmann::json webStatus() const;
    void queueLiveSettings(const server::SettingMap& changed);
    void applyLiveSettings();
    // A new camera format from the web UI (camera.width, camera.height, camera.fps), applied on
    // the capture thread while the caller waits: the running camera restarts streaming with it
    // (server::CaptureControl::applyFormat), or refuses it and keeps the old one. Returns a note
    // (a replay keeps its recorded size). Thread-safe; blocks up to 20 s.
    [[nodiscard]] Expected<std::string> changeCameraFormat(int width, int height, double fps);
    void serveFormatRequests(); // capture thread
    void endFormatRequests();   // capture thread, as it ends
    void formatChanged();       // capture thread: the format atomics, then updatePose()
    // The pose's intrinsics for the camera's image size now (capture thread, or start() before
    // it runs); a calibration made for another size gives no pose (pose_problem_, the fault bit).
    [[nodiscard]] bool faulted() const;              // the Modbus fault bit
    void watchImage(const server::FrameResult& r);   // io thread: the degraded-image alarm
    [[nodiscard]] std::uint16_t readerState() const; // HEARTBEAT's reader state bits
    void updatePose();
    void loadPoseRule(server::PoseConfig& pc) const; // the rule's settings into `pc`
    void runCapture();
    void logEvent(server::EventLevel level, const std::string& source, const std::string& message);
    Status startStream(const std::string& bind, int port);
    // A replay folder's calibration.json, if it holds one (validated in start()).
    Status readReplayCalibration(const std::filesystem::path& folder);
    // The counters of results and registers, computed at most every 100 ms (percentiles cost a
    // sort; the stream asks once per result and subscriber). Thread-safe.
    [[nodiscard]] protocol::ReaderCounters counters() const;

    boost::asio::io_context& io_;
    ServeOptions options_;
    std::unique_ptr<server::Store> store_;
    std::unique_ptr<server::FillLight> light_;
    std::unique_ptr<server::FrameSource> source_;
    server::SimulatedCamera* sim_ = nullptr; // source_, when simulated: its model's exact intrinsics
    bool replay_ = false;                    // source_ is a replay
    std::string source_id_;                  // source_->id(), for other threads
    std::optional<nlohmann::json> replay_calibration_;
    std::optional<nlohmann::json> calibration_file_; // the intrinsics in use, as a calibration file
    server::ResultBus bus_;
    std::unique_ptr<server::FramePipeline> pipeline_;
    server::FramePipeline::StreamId stream_ = 0;
    std::unique_ptr<server::ModbusServer> modbus_;
    std::unique_ptr<server::StreamServer> stream_server_;
    std::unique_ptr<server::FrameRecorder> recorder_;
    std::unique_ptr<WebUi> web_;
    // A format asked for by a web worker, answered by the capture thread.
    struct FormatRequest {
        int width = 0;
        int height = 0;
        double fps = 0;
        std::promise<Status> done;
        std::atomic<bool> abandoned{false}; // the asker stopped waiting: not applied
    };
    // Guards live_settings_, format_requests_, capture_done_ (web workers -> capture thread).
    std::mutex live_settings_mutex_;
    server::SettingMap live_settings_;
    std::deque<std::shared_ptr<FormatRequest>> format_requests_;
    bool capture_done_ = false;
    std::atomic<bool> calibration_dirty_{false}; // a calibration activated: updatePose() on the capture thread
    server::PoseConfig pose_base_;               // the stream's pose settings without intrinsics
    // The camera's format (set by the capture thread) and the last frame's size, for the status.
    std::atomic<int> format_width_{0}, format_height_{0}, frame_width_{0}, frame_height_{0};
    std::atomic<double> format_fps_{0};
    mutable std::mutex pose_mutex_; // guards pose_problem_, light_problem_
    std::string pose_problem_;      // why frames get no pose (empty: they do)
    std::string light_problem_;     // why the configured light is not driven (empty: it is)
    std::string light_driver_;      // light.driver at start; set before any other thread runs
    std::string light_id_;          // light_->id(), likewise
    std::atomic<bool> light_fault_{false};
    std::atomic<bool> calibration_mismatch_{false};
    std::shared_ptr<server::Subscription> modbus_feed_, control_feed_;
    // The camera's and light's live settings and the exposure loop (a camera that takes them:
    // simulated or V4L2, not a replay); used on the capture thread only, once started.
    std::unique_ptr<server::CaptureControl> control_;
    std::atomic<bool> stopping_{false};
    std::atomic<bool> camera_ok_{false};
    std::atomic<bool> light_on_{true};
    mutable server::ClockSyncCache clock_sync_; // the wall clock's NTP state, for the stream, Modbus and /api/status
    // A replay without --loop reached its end (and --exit-at-end was not given): the capture loop
    // goes on without a camera; ready cleared, fault not set, the Modbus finished bit set.
    std::atomic<bool> finished_{false};
    // The image too dark or too noisy for valid poses (DegradedImageMonitor, on the ordered
    // results' thread): a fault, with its own Modbus bit and event.
    std::atomic<bool> image_degraded_{false};
    server::DegradedImageMonitor image_monitor_; // io thread only (feedModbus)
    std::atomic<bool> exposure_at_limit_{true};  // the exposure loop's last decision (capture thread sets it)
    std::string image_problem_;                  // its reason while raised (camera_problem_mutex_)
    // The watchdog's view of the capture loop: its last round, and the camera's last frame (or a
    // replay's wait for one) (steady clock, ns).
    std::atomic<std::int64_t> capture_heartbeat_ns_{0};
    std::atomic<std::int64_t> last_frame_ns_{0};
    // Frames the camera skipped (corrupt, truncated) since start; the capture thread counts.
    std::atomic<std::uint64_t> skipped_frames_{0};
    std::uint64_t skips_unreported_ = 0; // capture thread: skipped since the last warning event
    std::string skip_unreported_;        // ... the last of them, named
    std::optional<std::chrono::steady_clock::time_point> skips_reported_at_; // the last warning
    // For the status (guarded by camera_problem_mutex_): why the camera is lost (the last error),
    // and {"time_ms", "what"} of the last skip (null before any).
    mutable std::mutex camera_problem_mutex_;
    std::string camera_problem_;
    nlohmann::json last_skipped_;
    std::thread capture_;
    std::optional<server::SystemdNotifier> notifier_;
    std::optional<server::Watchdog> watchdog_; // under systemd's watchdog (server/service/watchdog.hpp)
    boost::asio::steady_timer watchdog_timer_;
    boost::asio::steady_timer status_timer_;
    boost::asio::steady_timer housekeeping_timer_;
    boost::asio::steady_timer registry_timer_;
    // The store's marker registry as the detector's ids+registry read (server/service/
    // registry_watcher.hpp: its warm-up thread joined when it is reset, at stop).
    std::unique_ptr<server::RegistryWatcher> registry_;
    std::chrono::seconds flush_interval_{10};
    // The counters, the event retention and the store's condition (server/service/housekeeping.hpp):
    // made when the store opens; the store fault it keeps is read from any thread.
    std::unique_ptr<server::Housekeeping> housekeeping_;
    std::atomic<server::EventLevel> min_log_level_{server::EventLevel::Info}; // the web UI may change it
    std::atomic<double> exposure_us_{0}; // the capture thread's exposure, for the web UI's status
    std::optional<boost::asio::steady_timer> end_timer_;
    std::chrono::steady_clock::time_point started_;
    mutable std::mutex counters_mutex_;
    mutable protocol::ReaderCounters counters_cache_;
    mutable std::chrono::steady_clock::time_point counters_at_{};
    bool stopped_ = false;
};

} // namespace fima::app
