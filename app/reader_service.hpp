// The reader appliance's wiring (`fima serve`): the one place that knows every server part.
//
//   FrameSource --capture thread--> FramePipeline --> ResultBus --+--> Modbus image (ModbusServer)
//   (sim | replay | V4L2)            (workers)                    +--> StreamServer sessions
//   FillLight <-- exposure control (capture thread) <-------------+--> FrameRecorder (its thread)
//   Store: settings, calibration, events, counters
//
// Threads: the caller's thread runs the io_context (stream sessions, the Modbus image's updates,
// timers, signals); the capture loop's thread (server/service/capture_loop.hpp) reads the camera,
// submits frames and runs the exposure loop; the pipeline, the Modbus listener and the recorder
// own theirs; the registry watcher's short-lived thread computes each newly loaded registry's Data
// Matrix symbols. stop() joins them all in order: the camera first (no new frames), then the pipeline (drained: every
// frame taken is published), then the listeners, then the store. The stream's sessions end after stop(), on the
// io_context: each subscriber is sent every result queued for it, then ShuttingDown.
// Thread-safety: thread-bound to the thread that runs the io_context (start/stop from it).
#pragma once

#include <atomic>
#include <chrono>
#include <memory>
#include <mutex>
#include <optional>
#include <string>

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
#include "server/service/capture_loop.hpp"
#include "server/service/housekeeping.hpp"
#include "server/service/reader_health.hpp"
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
    // The camera and the light (server/service/camera_selection.hpp), the capture loop over them.
    Status openCamera();
    void feedModbus();
    // The Modbus status word's ready and fault bits and the light, from the capture loop's state
    // and the store fault (any thread: the image has its own mutex); on every change of either,
    // not only with the next result (a lost camera sends none).
    void publishFlags();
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
    // to the capture loop (which owns the camera and the light).
    Status startWeb(const std::string& bind, int port);
    [[nodiscard]] nlohmann::json webStatus() const;
    void queueLiveSettings(const server::SettingMap& changed);
    // Capture thread, after the live settings: the pose rule again when one of its settings changed.
    void liveSettingsApplied(const server::SettingMap& changed);
    // Ready, fault, finished, image degraded (server/service/reader_health.hpp), from the parts'
    // state now: the Modbus status word's bits and the stream's reader state. Any thread.
    [[nodiscard]] server::ReaderHealth health() const;
    void watchImage(const server::FrameResult& r); // io thread: the degraded-image alarm
    // The pose's intrinsics for the camera's image size now (server/service/intrinsics.hpp; the
    // capture thread, or start() before it runs); a calibration made for another size gives no
    // pose (pose_problem_, the fault bit).
    void updatePose();
    void loadPoseRule(server::PoseConfig& pc) const; // the rule's settings into `pc`
    void logEvent(server::EventLevel level, const std::string& source, const std::string& message);
    Status startStream(const std::string& bind, int port);
    // The counters of results and registers, computed at most every 100 ms (percentiles cost a
    // sort; the stream asks once per result and subscriber). Thread-safe.
    [[nodiscard]] protocol::ReaderCounters counters() const;

    boost::asio::io_context& io_;
    ServeOptions options_;
    std::unique_ptr<server::Store> store_;
    std::unique_ptr<server::FillLight> light_; // borrowed by the camera and the capture loop
    server::SimulatedCamera* sim_ = nullptr;   // the camera, when simulated: its model's exact intrinsics
    std::optional<nlohmann::json> replay_calibration_;
    std::optional<nlohmann::json> calibration_file_; // the intrinsics in use, as a calibration file
    server::ResultBus bus_;
    std::unique_ptr<server::FramePipeline> pipeline_;
    server::FramePipeline::StreamId stream_ = 0;
    // The capture thread (server/service/capture_loop.hpp): owns the camera once started.
    std::unique_ptr<server::CaptureLoop> capture_;
    std::unique_ptr<server::ModbusServer> modbus_;
    std::unique_ptr<server::StreamServer> stream_server_;
    std::unique_ptr<server::FrameRecorder> recorder_;
    std::unique_ptr<WebUi> web_;
    std::atomic<bool> calibration_dirty_{false}; // a calibration activated: updatePose() on the capture thread
    server::PoseConfig pose_base_;               // the stream's pose settings without intrinsics
    mutable std::mutex pose_mutex_;              // guards pose_problem_, light_problem_
    std::string pose_problem_;                   // why frames get no pose (empty: they do)
    std::string light_problem_;                  // why the configured light is not driven (empty: it is)
    std::string light_driver_;                   // light.driver at start; set before any other thread runs
    std::string light_id_;                       // light_->id(), likewise
    std::atomic<bool> light_fault_{false};
    std::atomic<bool> calibration_mismatch_{false};
    std::shared_ptr<server::Subscription> modbus_feed_, control_feed_;
    mutable server::ClockSyncCache clock_sync_; // the wall clock's NTP state, for the stream, Modbus and /api/status
    // The image too dark or too noisy for valid poses (DegradedImageMonitor, on the ordered
    // results' thread): a fault, with its own Modbus bit and event.
    std::atomic<bool> image_degraded_{false};
    server::DegradedImageMonitor image_monitor_; // io thread only (feedModbus)
    mutable std::mutex image_mutex_;             // guards image_problem_
    std::string image_problem_;                  // the monitor's reason while raised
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
    std::optional<boost::asio::steady_timer> end_timer_;
    std::chrono::steady_clock::time_point started_;
    mutable std::mutex counters_mutex_;
    mutable protocol::ReaderCounters counters_cache_;
    mutable std::chrono::steady_clock::time_point counters_at_{};
    bool stopped_ = false;
};

} // namespace fima::app
