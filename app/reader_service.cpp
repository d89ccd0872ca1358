#include "app/reader_service.hpp"

#include <fmt/format.h>
#include <spdlog/spdlog.h>

#include <algorithm>
#include <array>
#include <boost/asio/ip/address.hpp>
#include <boost/asio/post.hpp>
#include <filesystem>

#include "app/version.hpp"
#include "app/web_ui.hpp"
#include "core/common/log_text.hpp"
#include "core/pose/docking.hpp"
#include "protocol/stream_messages.hpp"
#include "server/camera/simulated_camera.hpp"
#include "server/net/reader_result_from_frame.hpp"
#include "server/service/camera_selection.hpp"
#include "server/service/intrinsics.hpp"
#include "server/service/reader_health.hpp"

namespace fima::app {
namespace setting = server::setting;
namespace {

std::int64_t nowMs() {
    return std::chrono::duration_cast<std::chrono::milliseconds>(std::chrono::system_clock::now().time_since_epoch())
        .count();
}

} // namespace

ReaderService::ReaderService(boost::asio::io_context& io, ServeOptions options)
    : io_(io), options_(std::move(options)), watchdog_timer_(io), status_timer_(io), housekeeping_timer_(io),
      registry_timer_(io) {}

ReaderService::~ReaderService() {
    try {
        stop();
    } catch (...) { // NOLINT(bugprone-empty-catch): a destructor must not throw; stop() logs what it can
    }
}

void ReaderService::logEvent(server::EventLevel level, const std::string& source, const std::string& text) {
    // Every line escaped and bounded here, whoever made it: no outside text forges a line.
    const std::string message = logText(text, 2048);
    switch (level) {
    case server::EventLevel::Error:
        spdlog::error("{}: {}", source, message);
        break;
    case server::EventLevel::Warning:
        spdlog::warn("{}: {}", source, message);
        break;
    default:
        spdlog::info("{}: {}", source, message);
        break;
    }
    // The web's events are the audit trail (who changed what, who was refused): kept whatever
    // log.level says, as `fima config` keeps its own.
    // A store that refuses writes (degraded, its file gone) takes no event: the log has it.
    if (store_ && !store_->readOnly() && store_->condition().health == server::StoreHealth::Ok &&
        (level >= min_log_level_ || source == "web")) {
        server::LogEvent e;
        e.time_ms = nowMs();
        e.level = level;
        e.source = source;
        e.message = message;
        if (auto s = store_->appendEvent(e); !s) spdlog::warn("store: cannot log an event: {}", s.error().message);
    }
}

Status ReaderService::start() {
    started_ = std::chrono::steady_clock::now();
    auto notifier = server::SystemdNotifier::fromEnvironment();
    if (!notifier) return notifier.error();
    notifier_ = *notifier;
    // A full disk at start-up is no reason to stop (docs/store.md §9): the store is read, every
    // change refused until there is room, and the PLC sees the fault bit, not a refused connection.
    server::StoreOptions store_options;
    store_options.serve_when_unwritable = true;
    store_options.read_only = options_.read_only_store;
    auto store = server::Store::open(options_.db, store_options);
    if (!store) return store.error();
    store_ = std::move(*store);
    // Before this run writes to the store: the event log's retention clock starts from its end.
    housekeeping_ = std::make_unique<server::Housekeeping>(
        *store_, options_.db, started_,
        [this]() -> std::optional<server::Housekeeping::Counts> {
            if (!pipeline_) return std::nullopt;
            return server::Housekeeping::Counts{pipeline_->stats(stream_), capture_ ? capture_->skippedFrames() : 0};
        },
        [this] { publishFlags(); },
        [this](server::EventLevel level, const std::string& source, const std::string& text, bool keep) {
            if (keep) return logEvent(level, source, text);
            spdlog::log(level >= server::EventLevel::Warning ? spdlog::level::warn : spdlog::level::info, "{}: {}",
                        source, text);
        });
    if (auto level = server::parseEventLevel(store_->get(setting::kLogLevel))) min_log_level_ = *level;
    flush_interval_ = std::chrono::seconds(store_->get(setting::kCountersFlushIntervalS));
    logEvent(server::EventLevel::Info, "service", "starting, store " + options_.db);
    if (store_->readOnly())
        logEvent(server::EventLevel::Warning, "store",
                 options_.db + " is read-only: settings cannot change and events are not kept");
    housekeeping_->noteConditionAtStart();
    if (const auto mode = store_->get(setting::kDetectorMode); mode != "dah")
        logEvent(server::EventLevel::Warning, "detector",
                 "detector.mode '" + mode + "' is for `fima detect`; the service reads DAH patterns");

    // Settings: the command line wins over the store for this run.
    const std::string bind_web = options_.bind.value_or(store_->get(setting::kWebBind));
    const std::string bind_modbus = options_.bind.value_or(store_->get(setting::kModbusBind));
    const int modbus_port = options_.modbus_port.value_or(store_->get(setting::kModbusPort));
    const std::string bind_stream = options_.bind.value_or(store_->get(setting::kStreamBind));
    const int stream_port = options_.stream_port.value_or(store_->get(setting::kStreamPort));

    if (auto s = openCamera(); !s) return s.error();

    server::PipelineOptions po;
    po.workers = options_.workers;
    po.detector.id_count = store_->get(setting::kDetectorIdCount);
    po.detector.max_hamming = store_->get(setting::kDetectorMaxHamming);
    po.detector.min_marker_side_px = store_->get(setting::kDetectorMinMarkerSidePx);
    pipeline_ = std::make_unique<server::FramePipeline>(po, bus_);
    server::StreamConfig sc;
    sc.name = capture_->id();
    sc.pose.pattern_size_mm = store_->get(setting::kPatternSizeMm);
    loadPoseRule(sc.pose);
    sc.pose.tracks.enabled = store_->get(setting::kDetectorTrackedReads);
    sc.pose.tracks.max_frames = store_->get(setting::kDetectorTrackMaxFrames);
    pose_base_ = sc.pose;
    stream_ = pipeline_->addStream(sc);
    updatePose(); // the intrinsics, for the camera's format
    registry_ = std::make_unique<server::RegistryWatcher>(
        *store_, store_->get(setting::kDetectorIdentifyByArucoPair), po.detector.id_count,
        [this](std::shared_ptr<const detect::MarkerRegistry> r) { pipeline_->setRegistry(std::move(r)); },
        [this](server::EventLevel level, const std::string& source, const std::string& text) {
            logEvent(level, source, text);
        });
    registry_->load();

    server::ModbusOptions mo;
    mo.bind_address = bind_modbus;
    mo.port = modbus_port;
    mo.identity.revision = kVersion;
    server::ModbusCallbacks cb;
    cb.clock_sync = [this] { return clock_sync_.current(); };
    cb.light = [this](std::size_t /*camera: one, the first*/, bool on) {
        capture_->setLightOn(on);
        publishFlags();
        spdlog::info("modbus: light {}", on ? "on" : "off");
    };
    modbus_ = std::make_unique<server::ModbusServer>(mo, cb);
    if (auto s = modbus_->start(); !s) return s.error();
    publishFlags(); // before the first result: a camera that did not open is a fault at once
    modbus_feed_ = bus_.subscribe(
        4, [this] { boost::asio::post(io_, [this] { feedModbus(); }); }, server::Pixels::Drop);
    if (auto s = startStream(bind_stream, stream_port); !s) return s.error();
    const int web_port = options_.web_port.value_or(store_->get(setting::kWebPort));
    if (auto s = startWeb(bind_web, web_port); !s) return s.error();

    if (options_.recordings && !options_.recordings->empty()) {
        server::RecorderOptions ro;
        ro.directory = *options_.recordings;
        ro.save_on_no_read = true;
        ro.calibration = calibration_file_; // a replay of a recording gives the same poses
        ro.max_bytes = static_cast<std::uint64_t>(store_->get(setting::kRecordingsMaxMb)) << 20;
        ro.keep_free_bytes = static_cast<std::uint64_t>(store_->get(setting::kRecordingsKeepFreeMb)) << 20;
        auto rec = server::FrameRecorder::create(ro, bus_);
        if (!rec) return rec.error();
        recorder_ = std::move(*rec);
        if (const auto removed = recorder_->stats().partials_removed; removed > 0)
            logEvent(server::EventLevel::Warning, "recorder",
                     std::to_string(removed) + " recording(s) left half-saved by an interrupted save removed from " +
                         *options_.recordings);
    }

    control_feed_ = bus_.subscribe(2);
    capture_->start();
    scheduleStatus();
    scheduleHousekeeping();
    watchRegistry();
    if (options_.run_for_s) {
        end_timer_.emplace(io_, std::chrono::milliseconds(static_cast<long>(*options_.run_for_s * 1000)));
        end_timer_->async_wait([this](const boost::system::error_code& e) {
            if (!e) io_.stop();
        });
    }
    const std::string serving = "serving: camera " + capture_->id() + ", Modbus " + bind_modbus + ":" +
                                std::to_string(modbus_->port()) + ", stream " + bind_stream + ":" +
                                std::to_string(streamPort()) + ", web http://" + bind_web + ":" +
                                std::to_string(webPort());
    logEvent(server::EventLevel::Info, "service", serving);
    if (!notifier_->ready(serving)) spdlog::warn("systemd: cannot send READY=1 to NOTIFY_SOCKET");
    startWatchdog();
    return Done{};
}

void ReaderService::startWatchdog() {
    const auto timeout = notifier_->watchdogTimeout();
    if (!timeout) return;
    const server::WatchdogTiming timing = server::watchdogTiming(*timeout);
    auto monitor = server::LivenessMonitor::create(timing.stall_limit);
    if (!monitor) {
        spdlog::error("systemd: {}; no watchdog pings", monitor.error().message);
        return;
    }
    watchdog_.emplace(
        *monitor,
        [this] {
            const auto st = pipeline_->stats(stream_);
            server::LivenessSample sample;
            sample.now = std::chrono::steady_clock::now();
            sample.capture_heartbeat = capture_->heartbeat();
            sample.capture = capture_->state();
            sample.last_frame = capture_->lastFrame();
            sample.emitted = st.emitted;
            sample.pending = st.waiting + st.in_flight;
            return sample;
        },
        [this] { return notifier_->watchdog(); },
        [this](server::EventLevel level, const std::string& text, bool keep) {
            if (keep) return logEvent(level, "watchdog", text);
            spdlog::warn("systemd: {}", text);
        });
    spdlog::info("systemd: watchdog {} ms, a stall counts after {} ms",
                 std::chrono::duration_cast<std::chrono::milliseconds>(*timeout).count(), timing.stall_limit.count());
    notifier_->watchdog();
    scheduleWatchdog(timing.tick);
}

void ReaderService::scheduleWatchdog(std::chrono::milliseconds tick) {
    watchdog_timer_.expires_after(tick);
    watchdog_timer_.async_wait([this, tick](const boost::system::error_code& e) {
        if (e || stopped_) return;
        watchdog_->tick();
        scheduleWatchdog(tick);
    });
}

Status ReaderService::startStream(const std::string& bind, int port) {
    boost::system::error_code ec;
    const auto address = boost::asio::ip::make_address(bind, ec);
    if (ec) return invalidArgument("stream: '" + bind + "' is not an IP address");
    server::StreamServerOptions so;
    so.counters = [this] { return counters(); };
    so.reader_state = [this] { return server::streamReaderState(health()); };
    so.clock_sync = [this] { return clock_sync_.current(); };
    stream_server_ = std::make_unique<server::StreamServer>(
        io_, bus_, boost::asio::ip::tcp::endpoint(address, static_cast<unsigned short>(port)), so);
    return stream_server_->start();
}

Status ReaderService::startWeb(const std::string& bind, int port) {
    WebUiOptions o;
    o.bind = bind;
    o.port = port;
    o.stream = capture_->id();
    o.status = [this] { return webStatus(); };
    o.apply_settings = [this](const server::SettingMap& changed) { queueLiveSettings(changed); };
    o.change_camera_format = [this](int width, int height, double fps) {
        return capture_->changeFormat(width, height, fps);
    };
    o.calibration_changed = [this] { calibration_dirty_ = true; };
    o.log_event = [this](server::EventLevel level, const std::string& source, const std::string& message) {
        logEvent(level, source, message);
    };
    std::error_code ec;
    const auto store_path = std::filesystem::absolute(options_.db, ec);
    if (!ec) o.setup_code_file = (store_path.parent_path() / "setup-code").string();
    web_ = std::make_unique<WebUi>(io_, *store_, bus_, std::move(o));
    return web_->start();
}

nlohmann::json ReaderService::webStatus() const {
    const protocol::ReaderCounters c = counters();
    const server::CaptureState state = capture_->state();
    const server::CaptureFormat format = capture_->format();
    const cv::Size frame = capture_->frameSize();
    nlohmann::json j{{"camera", capture_->id()},
                     {"camera_ok", capture_->cameraOk()},
                     {"camera_state", state == server::CaptureState::Reading
                                          ? "reading"
                                          : (state == server::CaptureState::Finished ? "finished" : "lost")},
                     {"skipped_frames", c.skipped_frames},
                     {"light_on", capture_->lightOn()},
                     {"fps", c.fps},
                     {"latency_ms_p50", c.latency_ms_p50},
                     {"latency_ms_p99", c.latency_ms_p99},
                     {"reads", c.reads},
                     {"no_reads", c.no_reads},
                     {"dropped_frames", c.dropped_frames},
                     {"uptime_s", c.uptime_s},
                     {"clock", protocol::clockSyncName(clock_sync_.current())},
                     {"exposure_us", capture_->exposureUs()},
                     {"camera_format", {{"width", format.width}, {"height", format.height}, {"fps", format.fps}}},
                     {"frame_size", {{"width", frame.width}, {"height", frame.height}}}};
    j["calibration_mismatch"] = calibration_mismatch_.load();
    if (store_) {
        // What the store can do: "ok", "disk_full" (at start-up: read-only until there is room),
        // "unwritable", "file_gone" (removed or replaced under the reader: restart it), "read_only",
        // or "write_failed" (the last counters write failed: a full disk while running, ...).
        const server::StoreCondition sc = store_->condition();
        const bool failed = sc.health == server::StoreHealth::Ok && housekeeping_->storeFault();
        j["store"] = {{"ok", sc.health == server::StoreHealth::Ok && !failed},
                      {"state", failed ? "write_failed" : server::storeHealthName(sc.health)},
                      {"problem", failed ? nlohmann::json("a write to the store failed: see the event log and the log")
                                  : sc.problem.empty() ? nlohmann::json()
                                                       : nlohmann::json(sc.problem)}};
    }
    {
        const std::string problem = capture_->problem();
        j["camera_problem"] =
            state != server::CaptureState::Lost || problem.empty() ? nlohmann::json() : nlohmann::json(problem);
        j["last_skipped"] = capture_->lastSkipped();
        const std::lock_guard lock(image_mutex_);
        j["image_degraded"] = !image_problem_.empty();
        j["image_problem"] = image_problem_.empty() ? nlohmann::json() : nlohmann::json(image_problem_);
    }
    {
        const std::lock_guard lock(pose_mutex_);
        j["pose_ok"] = pose_problem_.empty();
        j["pose_problem"] = pose_problem_.empty() ? nlohmann::json() : nlohmann::json(pose_problem_);
        j["light"] = {{"driver", light_driver_},
                      {"id", light_id_},
                      {"ok", light_problem_.empty()},
                      {"problem", light_problem_.empty() ? nlohmann::json() : nlohmann::json(light_problem_)}};
    }
    if (modbus_) j["modbus_clients"] = modbus_->stats().clients;
    if (stream_server_) j["stream_clients"] = stream_server_->stats().active;
    if (web_) {
        const auto ws = web_->stats();
        j["web"] = {{"viewers", ws.viewers}, {"frames_sent", ws.frames_sent}, {"frames_dropped", ws.frames_dropped}};
    }
    return j;
}

void ReaderService::queueLiveSettings(const server::SettingMap& changed) {
    capture_->queueSettings(changed);
    if (auto level = server::findValue(changed, setting::kLogLevel); level && *level) {
        if (auto l = server::parseEventLevel(**level)) min_log_level_ = *l;
    }
}

// On the capture thread, after the capture loop applied what the web UI stored live.
void ReaderService::liveSettingsApplied(const server::SettingMap& changed) {
    // What loadPoseRule reads.
    static constexpr std::array kPoseRule{setting::kPoseMaxPositionSdMm.name,  setting::kPoseMaxRotationSdDeg.name,
                                          setting::kPoseMaxRmsPx.name,         setting::kPoseMinCorners.name,
                                          setting::kPoseMinSpread.name,        setting::kPoseMaxAmbiguityDeg.name,
                                          setting::kDockingMaxXSdMm.name,      setting::kDockingMaxYSdMm.name,
                                          setting::kDockingMaxThetaSdDeg.name, setting::kDockingGeometry.name};
    const bool rule = std::any_of(kPoseRule.begin(), kPoseRule.end(),
                                  [&](std::string_view key) { return changed.find(key) != changed.end(); });
    if (rule) {
        loadPoseRule(pose_base_);
        updatePose();
    }
    logEvent(server::EventLevel::Info, "web", "settings applied live: " + nlohmann::json(changed).dump());
}

// The validity rule, the docking limits and the docking geometry from the store (docs/pose.md).
void ReaderService::loadPoseRule(server::PoseConfig& pc) const {
    pose::ValidityRule& r = pc.tracker.pose.validity;
    r.max_position_sd_mm = store_->get(setting::kPoseMaxPositionSdMm);
    r.max_rotation_sd_deg = store_->get(setting::kPoseMaxRotationSdDeg);
    r.max_rms_px = store_->get(setting::kPoseMaxRmsPx);
    r.min_points = store_->get(setting::kPoseMinCorners);
    r.min_spread = store_->get(setting::kPoseMinSpread);
    r.max_ambiguity_deg = store_->get(setting::kPoseMaxAmbiguityDeg);
    pose::DockingLimits& d = pc.docking_limits;
    d.max_x_sd_mm = store_->get(setting::kDockingMaxXSdMm);
    d.max_y_sd_mm = store_->get(setting::kDockingMaxYSdMm);
    d.max_theta_sd_deg = store_->get(setting::kDockingMaxThetaSdDeg);
    pc.docking.reset();
    if (auto g = pose::dockingGeometryFromJson(store_->get(setting::kDockingGeometry))) pc.docking = *g;
}

// The pose's intrinsics for the camera's format now: at start, after a format change, a reopen or
// a calibration activated.
void ReaderService::updatePose() {
    server::IntrinsicsSources sources;
    sources.replay_calibration = replay_calibration_;
    if (!replay_calibration_) {
        if (auto active = store_->activeCalibration(); active && *active) sources.active = **active;
    }
    if (sim_ != nullptr) sources.simulated = sim_->model();
    sources.image_size = capture_->imageSize();
    const server::IntrinsicsChoice choice = server::chooseIntrinsics(sources);
    server::PoseConfig pc = pose_base_;
    pc.camera = choice.camera;
    if (choice.image_size) pc.image_size = choice.image_size;
    pipeline_->setPoseConfig(stream_, pc);
    calibration_file_ = choice.calibration_file;
    if (recorder_) recorder_->setCalibration(choice.calibration_file);
    calibration_mismatch_ = choice.mismatch;
    const std::string& problem = choice.problem;
    bool changed = false;
    {
        const std::lock_guard lock(pose_mutex_);
        changed = problem != pose_problem_;
        pose_problem_ = problem;
    }
    if (changed && !problem.empty()) logEvent(server::EventLevel::Warning, "calibration", problem);
    if (changed && problem.empty()) logEvent(server::EventLevel::Info, "calibration", "poses are computed again");
}

Status ReaderService::openCamera() {
    server::CameraRequest request;
    request.camera = options_.camera.value_or(store_->get(setting::kCameraDevice));
    request.replay_real_time = options_.replay_real_time;
    request.replay_loop = options_.replay_loop;
    auto setup = server::selectCamera(request, *store_,
                                      [this](server::EventLevel level, const std::string& source,
                                             const std::string& message) { logEvent(level, source, message); });
    if (!setup) return setup.error();
    light_driver_ = setup->light_driver;
    if (!setup->light_problem.empty()) {
        {
            const std::lock_guard lock(pose_mutex_);
            light_problem_ = setup->light_problem;
        }
        light_fault_ = true;
    }
    light_ = std::move(setup->light);
    if (light_) light_id_ = light_->id();
    sim_ = setup->simulated;
    replay_calibration_ = std::move(setup->replay_calibration);
    if (replay_calibration_)
        logEvent(server::EventLevel::Info, "calibration", "using the replay's own calibration.json");

    server::CaptureLoopOptions options;
    options.replay = setup->replay;
    options.exit_at_end = options_.exit_at_end;
    server::CaptureLoopHooks hooks;
    hooks.submit = [this](server::Frame frame) { pipeline_->submit(stream_, std::move(frame)); };
    hooks.drain = [this] { pipeline_->drain(); };
    hooks.newest_result = [this] { return control_feed_ ? control_feed_->tryPop() : nullptr; };
    hooks.flags_changed = [this] { publishFlags(); };
    hooks.format_changed = [this] { updatePose(); };
    hooks.settings_applied = [this](const server::SettingMap& changed) { liveSettingsApplied(changed); };
    hooks.each_round = [this] {
        if (calibration_dirty_.exchange(false)) updatePose();
    };
    hooks.ended = [this] { boost::asio::post(io_, [this] { io_.stop(); }); };
    hooks.frames_skipped = [this] {
        if (modbus_) modbus_->updateCounters(counters()); // the register moves without a result
    };
    hooks.log = [this](server::EventLevel level, const std::string& source, const std::string& message) {
        logEvent(level, source, message);
    };
    capture_ = std::make_unique<server::CaptureLoop>(std::move(setup->source), light_.get(), options, std::move(hooks));
    // The stored camera and light settings (docs/store.md); a part refused is logged, the rest applies.
    auto stored = store_->settings();
    auto settings = stored ? server::captureSettingsFrom(*stored) : Expected<server::CaptureSettings>(stored.error());
    if (!settings && !options.replay) {
        logEvent(server::EventLevel::Warning, "camera", "stored camera settings unusable: " + settings.error().message);
    }
    capture_->open(settings ? *settings : server::defaultCaptureSettings());
    return Done{};
}

protocol::ReaderCounters ReaderService::counters() const {
    const auto now = std::chrono::steady_clock::now();
    const std::lock_guard lock(counters_mutex_);
    // Skips move without results (a camera that gives only corrupt frames): always the latest.
    counters_cache_.skipped_frames = static_cast<std::uint32_t>(capture_ ? capture_->skippedFrames() : 0);
    if (now - counters_at_ < std::chrono::milliseconds(100)) return counters_cache_;
    counters_at_ = now;
    protocol::ReaderCounters& c = counters_cache_;
    if (!pipeline_) return c;
    const auto st = pipeline_->stats(stream_);
    c.reads = static_cast<std::uint32_t>(st.reads);
    c.no_reads = static_cast<std::uint32_t>(st.no_reads);
    c.dropped_frames = static_cast<std::uint32_t>(st.dropped);
    c.fps = st.output_fps;
    c.latency_ms_p50 = st.latency_ms_p50;
    c.latency_ms_p99 = st.latency_ms_p99;
    c.uptime_s = static_cast<std::uint32_t>(std::chrono::duration_cast<std::chrono::seconds>(now - started_).count());
    return c;
}

void ReaderService::feedModbus() {
    server::ResultPtr latest;
    while (auto r = modbus_feed_->tryPop()) {
        watchImage(*r);
        latest = std::move(r);
    }
    if (!latest || !modbus_) return;
    modbus_->update(server::readerResultFromFrame(*latest), counters());
    publishFlags();
}

// On the io thread, every result in order: the degraded-image alarm (docs/pose.md).
void ReaderService::watchImage(const server::FrameResult& r) {
    server::FrameEvidence e;
    e.quality = r.quality;
    e.marker_in_view =
        !r.detection.patterns.empty() || r.detection.candidates_aruco > 0 || r.detection.candidates_dm > 0;
    e.exposure_at_limit = capture_->exposureAtLimit();
    const auto change = image_monitor_.update(e, std::chrono::steady_clock::now());
    if (!change) return;
    image_degraded_ = *change;
    {
        const std::lock_guard lock(image_mutex_);
        image_problem_ = *change ? image_monitor_.reason() : std::string();
    }
    if (*change) {
        logEvent(server::EventLevel::Warning, "camera",
                 "image degraded, no valid pose can come from it: " + image_monitor_.reason() +
                     " (a failed fill light, a fogged cover, the room dark for a visible-light camera?)");
    } else {
        logEvent(server::EventLevel::Info, "camera", "image good again");
    }
    publishFlags();
}

// The health rule is server/service/reader_health.hpp's; the inputs are the parts'.
server::ReaderHealth ReaderService::health() const {
    server::HealthInputs in;
    in.capture = capture_ ? capture_->state() : server::CaptureState::Lost;
    in.store_fault = housekeeping_ && housekeeping_->storeFault();
    in.calibration_mismatch = calibration_mismatch_;
    in.light_fault = light_fault_;
    in.image_degraded = image_degraded_;
    return server::readerHealth(in);
}

void ReaderService::publishFlags() {
    if (!modbus_ || !capture_) return;
    const server::ReaderHealth h = health();
    modbus_->setFlags(h.ready, h.fault, capture_->lightOn(), h.finished, h.image_degraded);
}

void ReaderService::scheduleStatus() {
    status_timer_.expires_after(options_.status_interval);
    status_timer_.async_wait([this](const boost::system::error_code& e) {
        if (e || stopped_) return;
        const auto st = pipeline_->stats(stream_);
        const auto mb = modbus_->stats();
        const auto ss = stream_server_->stats();
        const std::string line =
            fmt::format("{:.1f} fps, latency p50 {:.1f} ms p99 {:.1f} ms, reads {} no-reads {} dropped {}, "
                        "camera skipped {}, Modbus clients {}, stream clients {} (results sent {}, dropped {})",
                        st.output_fps, st.latency_ms_p50, st.latency_ms_p99, st.reads, st.no_reads, st.dropped,
                        capture_->skippedFrames(), mb.clients, ss.active, ss.results_sent, ss.results_dropped);
        spdlog::info("status: {}", line);
        notifier_->status(line);
        scheduleStatus();
    });
}

void ReaderService::scheduleHousekeeping() {
    housekeeping_->pruneIfDue(std::chrono::steady_clock::now());
    housekeeping_timer_.expires_after(flush_interval_);
    housekeeping_timer_.async_wait([this](const boost::system::error_code& e) {
        if (e || stopped_) return;
        housekeeping_->flushCounters();
        scheduleHousekeeping();
    });
}

void ReaderService::watchRegistry() {
    registry_timer_.expires_after(std::chrono::seconds(1));
    registry_timer_.async_wait([this](const boost::system::error_code& e) {
        if (e || stopped_) return;
        housekeeping_->checkStore();
        registry_->poll();
        watchRegistry();
    });
}

void ReaderService::stop() {
    if (stopped_) return;
    stopped_ = true;
    if (notifier_) notifier_->stopping();
    watchdog_timer_.cancel();
    status_timer_.cancel();
    housekeeping_timer_.cancel();
    registry_timer_.cancel();
    if (end_timer_) end_timer_->cancel();
    if (web_) web_->stop();         // before the store: its handlers use it
    if (capture_) capture_->stop(); // joins the capture thread, closes the camera
    registry_.reset();              // joins its warm-up thread
    if (pipeline_) {
        // Every frame taken is detected and published: each subscriber's queue holds every result.
        pipeline_->drain();
        pipeline_->stop();
    }
    if (housekeeping_) housekeeping_->flushCounters(); // the last counts, before the store closes
    if (modbus_) modbus_->stop();
    // Each subscriber is sent what its queue holds, then ShuttingDown, on the io_context, which the
    // caller runs until streamSessionsAlive() is 0 (docs/server.md, "Stopping it").
    if (stream_server_) stream_server_->stop();
    recorder_.reset();
    if (store_) {
        const server::ResultPtr last = bus_.latest(capture_ ? capture_->id() : std::string());
        logEvent(server::EventLevel::Info, "service",
                 last ? "stopped; the last result published: #" + std::to_string(last->sequence) : "stopped");
    }
    store_.reset();
}

int ReaderService::modbusPort() const { return modbus_ ? modbus_->port() : 0; }

int ReaderService::webPort() const { return web_ ? web_->port() : 0; }

std::size_t ReaderService::streamSessionsAlive() const { return stream_server_ ? stream_server_->sessionsAlive() : 0; }

int ReaderService::streamPort() const { return stream_server_ ? stream_server_->localEndpoint().port() : 0; }

} // namespace fima::app
