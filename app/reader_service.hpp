// The reader appliance's wiring (`fima serve`): the one place that knows every server part.
//
//   FrameSource --capture thread--> FramePipeline --> ResultBus --+--> Modbus image (ModbusServer)
//   (sim | replay | V4L2)            (workers,         (camera    +--> StreamServer sessions
//    one per camera, 1..4)            shared)           numbers)  +--> FrameRecorder (one per camera)
//   FillLight <-- exposure control (each capture thread) <--------+--> web UI live view
//   Store: settings, calibration, events, counters
//
// Threads: the caller's thread runs the io_context (stream sessions, the Modbus image's updates,
// timers, signals); each camera's capture loop thread (server/service/capture_loop.hpp) reads its
// camera, submits frames to its pipeline stream and runs its exposure loop; the pipeline (its
// workers serve every camera's stream in turn), the Modbus listener and the recorders own theirs;
// the registry watcher's short-lived thread computes each newly loaded registry's Data Matrix
// symbols; the MQTT publisher, when a broker is set, owns its thread and libmosquitto's network
// thread (server/fleet/fleet_publisher.hpp). stop() joins them all in order: the MQTT publisher
// (its deaths sent, bounded) and the web UI, then the cameras (no new frames), then the pipeline
// (drained: every frame taken is published), then the listeners, then the store. The stream's
// sessions end after stop(), on the io_context: each subscriber is sent every result queued for
// it, then ShuttingDown.
// Thread-safety: thread-bound to the thread that runs the io_context (start/stop from it).
#pragma once

#include <atomic>
#include <chrono>
#include <map>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <vector>

#include <boost/asio/io_context.hpp>
#include <boost/asio/steady_timer.hpp>
#include <nlohmann/json.hpp>

#include "core/common/expected.hpp"
#include "core/sim/scene.hpp"
#include "server/camera/frame_source.hpp"
#include "server/camera/simulated_camera.hpp"
#include "server/fleet/fleet_publisher.hpp"
#include "server/fleet/fleet_registry.hpp"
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
#include "web/reader_metrics.hpp"

namespace fima::web {
class ReadRateWatch;
} // namespace fima::web

namespace fima::app {

class WebUi;

// What the command line may say; each empty field falls back to the stored setting.
struct ServeOptions {
    std::string db = "fima.db";
    // --camera, each [NAME=]SPEC (server/camera/camera_list.hpp); none: the stored camera.device.
    std::vector<std::string> cameras;
    std::optional<std::string> bind; // every listener's address
    std::optional<int> web_port, modbus_port, stream_port;
    bool https = false;                      // --https: HTTPS on the web port for this run, whatever web.https says
    int workers = 0;                         // 0: one per core
    std::optional<std::string> recordings;   // folder; empty: no recorder
    std::chrono::seconds status_interval{5}; // the status line in the log
    std::optional<double> run_for_s;         // stop after this long (tests, demos)
    bool replay_real_time = true;
    bool exit_at_end = false;     // a finite replay ends the service
    bool replay_loop = false;     // a replay starts again at its end
    int replay_cache_mb = 0;      // --replay-cache-mb: each replay's decoded frames kept (ReplayOptions::cache_bytes)
    bool read_only_store = false; // --read-only-store: the store is read, never written (docs/store.md §9)
    std::optional<std::string> mqtt; // --mqtt URL: the MQTT broker for this run, whatever mqtt.broker says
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
    // The web UI asked for a restart (POST /api/restart): the io_context was stopped for it; the
    // caller stops the service as on SIGTERM and starts it again (app/cmd_serve.cpp).
    [[nodiscard]] bool restartRequested() const { return restart_requested_; }

  private:
    // One camera (docs/server.md "Several cameras"): its source, light, capture loop, pipeline
    // stream, pose settings, health and counters. Camera k is cameras_[k - 1].
    struct Camera { // NOLINT(clang-analyzer-optin.performance.Padding): grouped by role
        int number = 1;
        std::string name;
        std::string label;                        // "camera 2" in the log; "camera" with one camera
        std::unique_ptr<server::FillLight> light; // borrowed by the camera and the capture loop
        server::SimulatedCamera* sim = nullptr;   // the camera, when simulated: its model's exact intrinsics
        std::optional<nlohmann::json> replay_calibration;
        std::optional<nlohmann::json> calibration_file; // the intrinsics in use, as a calibration file
        server::FramePipeline::StreamId stream = 0;
        // The capture thread (server/service/capture_loop.hpp): owns the camera once started.
        std::unique_ptr<server::CaptureLoop> capture;
        std::unique_ptr<server::FrameRecorder> recorder;
        std::shared_ptr<server::Subscription> control_feed; // its results, for the exposure loop
        std::atomic<bool> calibration_dirty{false};         // a calibration activated: updatePose() on its thread
        server::PoseConfig pose_base;                       // the stream's pose settings without intrinsics
        mutable std::mutex mutex;                           // guards pose_problem, light_problem, image_problem
        std::string pose_problem;                           // why frames get no pose (empty: they do)
        std::string light_problem;                          // why the configured light is not driven (empty: it is)
        std::string image_problem;                          // the image monitor's reason while raised
        std::string light_driver; // light.driver as it applies to this camera; set before other threads run
        std::string light_id;     // light->id(), likewise
        std::atomic<bool> light_fault{false};
        std::atomic<bool> calibration_mismatch{false};
        // The image too dark or too noisy for valid poses (DegradedImageMonitor, on the io thread):
        // a fault, with its own Modbus bit and event.
        std::atomic<bool> image_degraded{false};
        server::DegradedImageMonitor image_monitor; // io thread only (feedModbus)
        web::ResultMetrics result_metrics;          // its results' latency and failures, for /metrics (feedModbus)
        std::atomic<bool> ended{false};             // a replay ended (exit_at_end)
        mutable std::mutex counters_mutex;
        mutable protocol::ReaderCounters counters_cache;
        mutable std::chrono::steady_clock::time_point counters_at{};
    };

    // The cameras (server/service/camera_selection.hpp), each with its capture loop.
    Status openCameras();
    Status openCamera(Camera& c, const std::string& spec);
    void feedModbus();
    // The Modbus status word's ready and fault bits and the light, from the capture loop's state
    // and the store fault (any thread: the image has its own mutex); on every change of either,
    // not only with the next result (a lost camera sends none).
    void publishFlags();
    void publishFlags(const Camera& c);
    void scheduleStatus();
    // Under systemd (docs/deploy.md): READY=1 once serving, then every tick a WATCHDOG=1 ping
    // while the LivenessMonitor says every capture loop and the pipeline make progress.
    void startWatchdog();
    void scheduleWatchdog(std::chrono::milliseconds tick);
    // Every counters.flush_interval_s: housekeeping_'s counters flush; every hour (and at start):
    // its event retention.
    void scheduleHousekeeping();
    // Every second: the store's condition (housekeeping_), and the marker registry loaded again
    // when it changed (registry_).
    void watchRegistry();
    // The web UI (app/web_ui.hpp): its status hook, and stored settings that apply live, handed
    // to the capture loops (which own the cameras and the lights).
    Status startWeb(const std::string& bind, int port);
    [[nodiscard]] nlohmann::json webStatus() const;
    [[nodiscard]] nlohmann::json cameraStatus(const Camera& c) const;
    // GET /metrics' values (app/reader_service_metrics.cpp): webStatus()'s, with the pipeline's
    // counts, the results' histograms and the listeners' totals. Any thread.
    [[nodiscard]] Expected<web::ReaderMetrics> metrics() const;
    void queueLiveSettings(int camera, const server::SettingMap& changed);
    // A capture thread, after the live settings: the pose rule again when one of its settings changed.
    void liveSettingsApplied(Camera& c, const server::SettingMap& changed);
    // Ready, fault, finished, image degraded (server/service/reader_health.hpp), from the parts'
    // state now: the Modbus status word's bits and the stream's reader state. Any thread.
    [[nodiscard]] server::ReaderHealth health(const Camera& c) const;
    void watchImage(Camera& c, const server::FrameResult& r); // io thread: the degraded-image alarm
    // The pose's intrinsics for the camera's image size now (server/service/intrinsics.hpp; its
    // capture thread, or start() before it runs); a calibration made for another size gives no
    // pose (pose_problem, the fault bit).
    void updatePose(Camera& c);
    void loadPoseRule(server::PoseConfig& pc, int camera) const; // the rule's and camera's settings into `pc`
    void logEvent(server::EventLevel level, const std::string& source, const std::string& message);
    // The settings this run started with for each camera, the command line's among them, and its
    // overrides in words (web/running_settings.hpp): what the web UI shows as in effect.
    void noteStartedSettings();
    // From a web worker: the io_context stops once the answer has had time to go out.
    void requestRestart();
    // Every second: each camera's read counts to the read-rate watch, and its warnings logged.
    void watchReadRates();
    Status startStream(const std::string& bind, int port);
    Status startRecorders();
    // The MQTT publisher (server/fleet/fleet_publisher.hpp, app/reader_service_fleet.cpp) when
    // mqtt.broker or --mqtt names a broker; its status snapshot is fleetSnapshot() (any thread).
    // Errors: only a --mqtt URL that is not one (a stored setting's problem is logged, MQTT off).
    Status startFleet();
    [[nodiscard]] fleet::ReaderSnapshot fleetSnapshot() const;
    // The counters of a camera's results and registers, computed at most every 100 ms
    // (percentiles cost a sort; the stream asks once per result and subscriber). Thread-safe.
    [[nodiscard]] protocol::ReaderCounters counters(const Camera& c) const;
    [[nodiscard]] Camera& first() const { return *cameras_.front(); }
    // Camera `number` (1..), or camera 1 for a number out of range.
    [[nodiscard]] Camera& cameraNumbered(int number) const {
        return number >= 1 && static_cast<std::size_t>(number) <= cameras_.size()
                   ? *cameras_[static_cast<std::size_t>(number - 1)]
                   : first();
    }

    boost::asio::io_context& io_;
    ServeOptions options_;
    std::unique_ptr<server::Store> store_;
    server::ResultBus bus_;
    std::unique_ptr<server::FramePipeline> pipeline_;
    std::vector<std::unique_ptr<Camera>> cameras_; // 1..kMaxCameras, fixed once start() made them
    std::unique_ptr<server::ModbusServer> modbus_;
    std::unique_ptr<server::StreamServer> stream_server_;
    std::unique_ptr<WebUi> web_;
    std::shared_ptr<server::Subscription> modbus_feed_;
    mutable server::ClockSyncCache clock_sync_; // the wall clock's NTP state, for the stream, Modbus and /api/status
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
    std::vector<server::SettingMap> started_settings_; // camera k's at [k - 1]; fixed once start() made them
    std::map<std::string, std::string, std::less<>> overrides_;
    std::unique_ptr<web::ReadRateWatch> read_rate_; // web/read_rate.hpp; thread-safe
    // The fleet's marker registry (docs/fleet.md "Fleet registry") while fleet.registry_topic is set:
    // fed by fleet_'s network thread, so declared before it (destroyed after it); thread-safe.
    std::unique_ptr<fleet::FleetRegistrySync> fleet_registry_;
    std::unique_ptr<fleet::FleetPublisher> fleet_; // its own thread; stopped first in stop()
    std::string fleet_problem_;                    // why MQTT is off although a broker is set (set in start())
    std::optional<boost::asio::steady_timer> restart_timer_;
    std::atomic<bool> restart_requested_{false};
    bool stopped_ = false;
};

} // namespace fima::app
