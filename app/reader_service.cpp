#include "app/reader_service.hpp"

#include <fmt/format.h>
#include <pthread.h>
#include <spdlog/spdlog.h>

#include <algorithm>
#include <array>
#include <boost/asio/ip/address.hpp>
#include <boost/asio/post.hpp>
#include <filesystem>
#include <fstream>
#include <future>
#include <map>
#include <sstream>

#include "app/version.hpp"
#include "app/web_ui.hpp"
#include "core/calib/calibration.hpp"
#include "core/common/bounded_json.hpp"
#include "core/common/log_text.hpp"
#include "core/pose/docking.hpp"
#include "protocol/stream_messages.hpp"
#include "server/camera/replay_source.hpp"
#include "server/camera/simulated_camera.hpp"
#include "server/camera/v4l2_camera.hpp"
#include "server/light/light_driver.hpp"
#include "server/light/simulated_light.hpp"
#include "server/net/reader_result_from_frame.hpp"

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
            return server::Housekeeping::Counts{pipeline_->stats(stream_), skipped_frames_.load()};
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
    sc.name = source_->id();
    sc.pose.pattern_size_mm = store_->get(setting::kPatternSizeMm);
    if (replay_calibration_) {
        if (auto cal = calib::calibrationFromJson(*replay_calibration_); !cal)
            return invalidArgument("replay: calibration.json: " + cal.error().message);
        logEvent(server::EventLevel::Info, "calibration", "using the replay's own calibration.json");
    }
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
    cb.light = [this](bool on) {
        light_on_ = on;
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
    capture_heartbeat_ns_ = std::chrono::steady_clock::now().time_since_epoch().count();
    last_frame_ns_ = capture_heartbeat_ns_.load();
    capture_ = std::thread([this] { captureLoop(); });
    scheduleStatus();
    scheduleHousekeeping();
    watchRegistry();
    if (options_.run_for_s) {
        end_timer_.emplace(io_, std::chrono::milliseconds(static_cast<long>(*options_.run_for_s * 1000)));
        end_timer_->async_wait([this](const boost::system::error_code& e) {
            if (!e) io_.stop();
        });
    }
    const std::string serving = "serving: camera " + source_->id() + ", Modbus " + bind_modbus + ":" +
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
            sample.capture_heartbeat = std::chrono::steady_clock::time_point(
                std::chrono::steady_clock::duration(capture_heartbeat_ns_.load()));
            sample.capture = captureState();
            sample.last_frame =
                std::chrono::steady_clock::time_point(std::chrono::steady_clock::duration(last_frame_ns_.load()));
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

Status ReaderService::readReplayCalibration(const std::filesystem::path& folder) {
    const std::filesystem::path file = folder / "calibration.json";
    std::error_code ec;
    if (!std::filesystem::is_regular_file(file, ec)) return Done{};
    std::ifstream in(file);
    std::stringstream text;
    text << in.rdbuf();
    if (!in) return ioError("replay: cannot read " + file.string());
    // Within the JSON limits (nested at most 64 deep, 16 MiB) before anything is built.
    auto json = parseBoundedJson(text.str());
    if (!json) {
        const std::string& why = json.error().message;
        return invalidArgument("replay: " + file.string() + (isJsonLimitError(why) ? ": " + why : " is not JSON"));
    }
    replay_calibration_ = std::move(*json);
    return Done{};
}

Status ReaderService::startStream(const std::string& bind, int port) {
    boost::system::error_code ec;
    const auto address = boost::asio::ip::make_address(bind, ec);
    if (ec) return invalidArgument("stream: '" + bind + "' is not an IP address");
    server::StreamServerOptions so;
    so.counters = [this] { return counters(); };
    so.reader_state = [this] { return readerState(); };
    so.clock_sync = [this] { return clock_sync_.current(); };
    stream_server_ = std::make_unique<server::StreamServer>(
        io_, bus_, boost::asio::ip::tcp::endpoint(address, static_cast<unsigned short>(port)), so);
    return stream_server_->start();
}

Status ReaderService::startWeb(const std::string& bind, int port) {
    WebUiOptions o;
    o.bind = bind;
    o.port = port;
    o.stream = source_->id();
    o.status = [this] { return webStatus(); };
    o.apply_settings = [this](const server::SettingMap& changed) { queueLiveSettings(changed); };
    o.change_camera_format = [this](int width, int height, double fps) {
        return changeCameraFormat(width, height, fps);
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
    nlohmann::json j{
        {"camera", source_ ? source_->id() : ""},
        {"camera_ok", camera_ok_.load()},
        {"camera_state", captureState() == server::CaptureState::Reading
                             ? "reading"
                             : (captureState() == server::CaptureState::Finished ? "finished" : "lost")},
        {"skipped_frames", c.skipped_frames},
        {"light_on", light_on_.load()},
        {"fps", c.fps},
        {"latency_ms_p50", c.latency_ms_p50},
        {"latency_ms_p99", c.latency_ms_p99},
        {"reads", c.reads},
        {"no_reads", c.no_reads},
        {"dropped_frames", c.dropped_frames},
        {"uptime_s", c.uptime_s},
        {"clock", protocol::clockSyncName(clock_sync_.current())},
        {"exposure_us", exposure_us_.load()},
        {"camera_format",
         {{"width", format_width_.load()}, {"height", format_height_.load()}, {"fps", format_fps_.load()}}},
        {"frame_size", {{"width", frame_width_.load()}, {"height", frame_height_.load()}}}};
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
        const std::lock_guard lock(camera_problem_mutex_);
        j["camera_problem"] =
            camera_ok_ || finished_ || camera_problem_.empty() ? nlohmann::json() : nlohmann::json(camera_problem_);
        j["last_skipped"] = last_skipped_;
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
    const std::lock_guard lock(live_settings_mutex_);
    for (const auto& [key, value] : changed)
        live_settings_[key] = value;
    if (auto level = server::findValue(changed, setting::kLogLevel); level && *level) {
        if (auto l = server::parseEventLevel(**level)) min_log_level_ = *l;
    }
}

// On the capture thread: what the web UI stored that applies without a restart.
void ReaderService::applyLiveSettings() {
    server::SettingMap changed;
    {
        const std::lock_guard lock(live_settings_mutex_);
        changed.swap(live_settings_);
    }
    if (changed.empty()) return;
    if (control_) {
        const server::CaptureSettings before = control_->settings();
        for (const auto& problem : control_->apply(changed))
            logEvent(server::EventLevel::Warning, "camera", "a setting is not applied: " + problem);
        const server::CaptureSettings& after = control_->settings();
        if (after.width != before.width || after.height != before.height || after.fps != before.fps) formatChanged();
    }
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

Expected<std::string> ReaderService::changeCameraFormat(int width, int height, double fps) {
    if (replay_) {
        return "the camera is a replay (" + source_id_ +
               "): it keeps its recorded frame size and rate; the format is stored for a live camera";
    }
    auto request = std::make_shared<FormatRequest>();
    request->width = width;
    request->height = height;
    request->fps = fps;
    auto answer = request->done.get_future();
    {
        const std::lock_guard lock(live_settings_mutex_);
        if (capture_done_) return std::string("the capture has ended: the format applies at the next start");
        format_requests_.push_back(request);
    }
    // A V4L2 restart takes well under a second; the capture thread looks between two grabs.
    if (answer.wait_for(std::chrono::seconds(20)) != std::future_status::ready) {
        request->abandoned = true;
        return ioError("the camera did not answer within 20 s: the format is not changed");
    }
    if (auto s = answer.get(); !s) return s.error();
    return std::string();
}

// On the capture thread: the formats asked for through the web UI, in order, each answered.
void ReaderService::serveFormatRequests() {
    std::deque<std::shared_ptr<FormatRequest>> requests;
    {
        const std::lock_guard lock(live_settings_mutex_);
        requests.swap(format_requests_);
    }
    for (const auto& r : requests) {
        if (r->abandoned) continue;
        const std::string format = server::describeFormat(r->width, r->height, r->fps);
        Status s = control_ ? control_->applyFormat(r->width, r->height, r->fps) : Status(Done{});
        if (s) {
            logEvent(server::EventLevel::Info, "camera", "format now " + format);
            formatChanged();
        } else {
            logEvent(server::EventLevel::Warning, "camera",
                     "format " + format + " refused, the previous one is kept: " + s.error().message);
        }
        r->done.set_value(std::move(s));
    }
}

// On the capture thread, as it ends: requests not served are answered, later ones refused.
void ReaderService::endFormatRequests() {
    std::deque<std::shared_ptr<FormatRequest>> requests;
    {
        const std::lock_guard lock(live_settings_mutex_);
        capture_done_ = true;
        requests.swap(format_requests_);
    }
    for (const auto& r : requests)
        r->done.set_value(ioError("the capture has ended: the format is not changed"));
}

void ReaderService::formatChanged() {
    const server::CameraSettings now = source_->current();
    format_width_ = now.width.value_or(control_ ? control_->settings().width : 0);
    format_height_ = now.height.value_or(control_ ? control_->settings().height : 0);
    format_fps_ = now.fps.value_or(control_ ? control_->settings().fps : 0);
    updatePose();
}

// The pose's intrinsics for the camera's format now (at start, after a format change, a reopen or
// a calibration activated): a replay's own calibration.json; else the active calibration, if it
// was made for this image size (otherwise no pose, and the reason in the status, the event log
// and the Modbus fault bit); else, for the simulated camera, its own model at this size.
void ReaderService::updatePose() {
    server::PoseConfig pc = pose_base_;
    const server::CameraSettings now = source_->current();
    std::optional<cv::Size> size;
    if (now.width && now.height) {
        size = cv::Size(*now.width, *now.height);
    } else if (control_) {
        size = cv::Size(control_->settings().width, control_->settings().height);
    }
    std::string problem;
    bool mismatch = false;
    std::optional<nlohmann::json> file;
    const auto use = [&](const calib::CameraCalibration& cal, const nlohmann::json& json) {
        pose::CameraIntrinsics intr;
        intr.matrix = cal.camera_matrix;
        intr.distortion = cal.distortion;
        pc.camera = intr;
        if (cal.image_size.area() > 0) pc.image_size = cal.image_size;
        file = json;
    };
    const auto sizeText = [](cv::Size z) { return std::to_string(z.width) + "x" + std::to_string(z.height); };
    if (replay_calibration_) {
        if (auto cal = calib::calibrationFromJson(*replay_calibration_)) use(*cal, *replay_calibration_);
    } else if (auto active = store_->activeCalibration(); active && *active) {
        const server::CalibrationRecord& record = **active;
        auto cal = calib::parseCalibration(record.calibration.dump());
        if (!cal) {
            problem = "the active calibration '" + record.name + "' is unusable: " + cal.error().message;
        } else if (size && cal->image_size.area() > 0 && cal->image_size != *size) {
            mismatch = true;
            problem = "the active calibration '" + record.name + "' was made for " + sizeText(cal->image_size) +
                      ", the camera delivers " + sizeText(*size) + ": no pose until a calibration for " +
                      sizeText(*size) + " is activated";
        } else {
            use(*cal, record.calibration);
        }
    } else if (sim_ != nullptr) {
        const sim::CameraModel& model = sim_->model();
        pose::CameraIntrinsics intr;
        intr.matrix = model.matrix();
        pc.camera = intr;
        pc.image_size = cv::Size(model.width, model.height);
        file = calib::calibrationJson(calib::calibrationOfModel(model));
    } else {
        problem = "no active calibration: patterns are read without pose";
    }
    pipeline_->setPoseConfig(stream_, pc);
    calibration_file_ = file;
    if (recorder_) recorder_->setCalibration(file);
    calibration_mismatch_ = mismatch;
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
    const std::string camera = options_.camera.value_or(store_->get(setting::kCameraDevice));
    const bool simulated = camera == "sim" || camera.empty();
    // The fill light (light.driver, read at start): a GPIO or PWM light that cannot be opened is
    // no reason to stop: the service runs without one and says so (status, event log, fault bit).
    auto stored_settings = store_->settings();
    auto driver = stored_settings ? server::lightDriverFrom(*stored_settings)
                                  : Expected<server::LightDriverOptions>(stored_settings.error());
    if (!driver) {
        logEvent(server::EventLevel::Warning, "light", "stored light settings unusable: " + driver.error().message);
        driver = server::LightDriverOptions{};
    }
    light_driver_ = std::string(server::lightDriverName(driver->driver));
    const bool simulated_light =
        driver->driver == server::LightDriver::Simulated || (driver->driver == server::LightDriver::Auto && simulated);
    if (driver->driver == server::LightDriver::Gpio || driver->driver == server::LightDriver::Pwm) {
        if (auto light = server::openHardwareLight(*driver); light) {
            light_ = std::move(*light);
            logEvent(server::EventLevel::Info, "light", "fill light " + light_->id());
        } else {
            {
                const std::lock_guard lock(pose_mutex_);
                light_problem_ = light.error().message + ": the reader runs without a fill light";
            }
            light_fault_ = true;
            logEvent(server::EventLevel::Error, "light",
                     light.error().message + ": the reader runs without a fill light");
        }
    } else if (driver->driver == server::LightDriver::Simulated && !simulated) {
        logEvent(server::EventLevel::Warning, "light",
                 "light.driver simulated: only the simulated camera sees a simulated light");
    }
    std::error_code ec;
    if (simulated) {
        auto light = simulated_light ? std::make_unique<server::SimulatedLight>() : nullptr;
        server::SimulatedCameraOptions o;
        o.fps = store_->get(setting::kCameraFps);
        o.exposure_us = store_->get(setting::kCameraExposureUs);
        auto cam = std::make_unique<server::SimulatedCamera>(o, light.get());
        server::CameraSettings size; // its model scaled to the stored size, before anything is rendered
        size.width = store_->get(setting::kCameraWidth);
        size.height = store_->get(setting::kCameraHeight);
        if (auto s = cam->apply(size); !s)
            logEvent(server::EventLevel::Warning, "camera", "the stored size is not applied: " + s.error().message);
        sim_ = cam.get();
        if (light) light_ = std::move(light);
        source_ = std::move(cam);
    } else if (std::filesystem::is_directory(camera, ec) ||
               (std::filesystem::is_regular_file(camera, ec) && camera.rfind("/dev/", 0) != 0)) {
        server::ReplayOptions o;
        o.path = camera;
        o.real_time = options_.replay_real_time;
        o.loop = options_.replay_loop;
        if (auto s = server::validate(o); !s) return s.error();
        if (auto s = readReplayCalibration(camera); !s) return s.error();
        source_ = std::make_unique<server::ReplaySource>(o);
        replay_ = true;
    } else {
        server::V4l2Options o;
        o.device = camera;
        o.width = store_->get(setting::kCameraWidth);
        o.height = store_->get(setting::kCameraHeight);
        o.fps = store_->get(setting::kCameraFps);
        o.exposure_us = store_->get(setting::kCameraExposureUs);
        o.gain_db = store_->get(setting::kCameraGainDb);
        // A GPIO light strobes at each exposure start where the driver sends frame-sync events.
        if (driver->driver == server::LightDriver::Gpio) o.frame_sync_light = light_.get();
        source_ = std::make_unique<server::V4l2Camera>(o);
    }
    if (auto s = source_->open(); !s) {
        // Not fatal: the capture thread retries, the fault bit tells the PLC.
        logEvent(server::EventLevel::Error, "camera", source_->id() + ": " + s.error().message);
        const std::lock_guard lock(camera_problem_mutex_);
        camera_problem_ = s.error().message;
    } else {
        camera_ok_ = true;
    }
    source_id_ = source_->id();
    if (light_) light_id_ = light_->id();
    if (!replay_) {
        // The stored camera and light settings (docs/store.md); a part refused is logged, the rest applies.
        auto stored = store_->settings();
        auto settings =
            stored ? server::captureSettingsFrom(*stored) : Expected<server::CaptureSettings>(stored.error());
        if (!settings) {
            logEvent(server::EventLevel::Warning, "camera",
                     "stored camera settings unusable: " + settings.error().message);
            settings = server::defaultCaptureSettings();
        }
        control_ = std::make_unique<server::CaptureControl>(*source_, light_.get(), server::ExposureControlOptions{});
        for (const auto& problem : control_->start(*settings))
            logEvent(server::EventLevel::Warning, "camera", "a stored setting is not applied: " + problem);
        exposure_us_ = control_->exposure().exposure_us;
    }
    const server::CameraSettings now = source_->current();
    format_width_ = now.width.value_or(control_ ? control_->settings().width : 0);
    format_height_ = now.height.value_or(control_ ? control_->settings().height : 0);
    format_fps_ = now.fps.value_or(control_ ? control_->settings().fps : 0);
    return Done{};
}

void ReaderService::captureLoop() {
    // Named for `top -H`, gdb and the watchdog's test (which freezes this thread alone).
    ::pthread_setname_np(::pthread_self(), "fima-capture");
    runCapture();
    endFormatRequests();
}

void ReaderService::runCapture() {
    auto last_retry = std::chrono::steady_clock::now();
    const auto steadyNs = [] { return std::chrono::steady_clock::now().time_since_epoch().count(); };
    while (!stopping_) {
        capture_heartbeat_ns_ = steadyNs();
        serveFormatRequests();
        if (calibration_dirty_.exchange(false)) updatePose();
        reportSkipped();
        if (finished_) { // a replay's end: nothing to read, the loop still comes round (the watchdog)
            std::this_thread::sleep_for(std::chrono::milliseconds(100));
            continue;
        }
        if (!source_->isOpen()) {
            setCameraOk(false);
            if (std::chrono::steady_clock::now() - last_retry < std::chrono::seconds(1)) {
                std::this_thread::sleep_for(std::chrono::milliseconds(100));
                continue;
            }
            last_retry = std::chrono::steady_clock::now();
            if (auto s = source_->open(); s) {
                formatChanged(); // the device may answer another size than before
            } else {
                const std::lock_guard lock(camera_problem_mutex_);
                camera_problem_ = s.error().message;
            }
            continue; // back (ready, no fault) with its first frame: an open that yields nothing is not
        }
        applyLiveSettings();
        if (control_) exposure_us_ = control_->exposure().exposure_us;
        server::GrabResult g = source_->grab(std::chrono::milliseconds(200));
        if (g.skipped > 0) noteSkipped(g);
        switch (g.status) {
        case server::GrabStatus::Ok:
            last_frame_ns_ = steadyNs();
            if (!camera_ok_) logEvent(server::EventLevel::Info, "camera", source_->id() + " is back");
            setCameraOk(true);
            frame_width_ = g.frame.gray.cols;
            frame_height_ = g.frame.gray.rows;
            pipeline_->submit(stream_, std::move(g.frame));
            break;
        case server::GrabStatus::Timeout:
            if (replay_) last_frame_ns_ = steadyNs(); // a replay waits for a frame's recorded time
            break;
        case server::GrabStatus::EndOfStream:
            source_->close();
            if (options_.exit_at_end) {
                finished_ = true;
                logEvent(server::EventLevel::Info, "camera", source_->id() + ": end of the replay");
                pipeline_->drain();
                boost::asio::post(io_, [this] { io_.stop(); });
                return;
            }
            // On purpose, and visible: ready cleared, no fault, the Modbus finished bit set, once
            // every frame taken has its result. finished_ first: ready is camera_ok_ && !finished_,
            // so no publication in between shows ready with finished, or a fault.
            pipeline_->drain();
            finished_ = true;
            camera_ok_ = false;
            logEvent(server::EventLevel::Info, "camera",
                     source_->id() + ": end of the replay: no more results (status: finished; --loop replays again)");
            publishFlags();
            break;
        case server::GrabStatus::Lost:
            // Said once a loss: a camera retried that opens and still yields nothing is the same loss.
            if (camera_ok_) logEvent(server::EventLevel::Error, "camera", source_->id() + " lost: " + g.error);
            {
                const std::lock_guard lock(camera_problem_mutex_);
                camera_problem_ = g.error;
            }
            source_->close();
            setCameraOk(false);
            break;
        }
        // The exposure loop, on the newest result (it never waits for one); in manual mode it
        // leaves exposure and brightness alone.
        if (auto r = control_feed_->tryPop(); r && control_) {
            const auto decision = control_->onMeasured(server::measureExposure(r->frame.gray, r->detection));
            exposure_at_limit_ = !decision || decision->at_limit; // manual mode: no decision, no control
        }
        if (control_) control_->setLightOn(light_on_);
    }
}

protocol::ReaderCounters ReaderService::counters() const {
    const auto now = std::chrono::steady_clock::now();
    const std::lock_guard lock(counters_mutex_);
    // Skips move without results (a camera that gives only corrupt frames): always the latest.
    counters_cache_.skipped_frames = static_cast<std::uint32_t>(skipped_frames_.load());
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
    e.exposure_at_limit = !control_ || exposure_at_limit_;
    const auto change = image_monitor_.update(e, std::chrono::steady_clock::now());
    if (!change) return;
    image_degraded_ = *change;
    {
        const std::lock_guard lock(camera_problem_mutex_);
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

// fault: the camera is lost, the store refuses writes, the active calibration does not fit the
// camera's image size, or the configured light could not be opened (docs/modbus.md).
// A finished replay is not ready and no fault either (the Modbus finished bit says why).
bool ReaderService::faulted() const {
    return (!camera_ok_ && !finished_) || (housekeeping_ && housekeeping_->storeFault()) || calibration_mismatch_ ||
           light_fault_ || image_degraded_;
}

void ReaderService::publishFlags() {
    if (modbus_) modbus_->setFlags(camera_ok_ && !finished_, faulted(), light_on_, finished_, image_degraded_);
}

std::uint16_t ReaderService::readerState() const {
    namespace ps = protocol::stream;
    std::uint16_t s = 0;
    if (camera_ok_ && !finished_) s |= ps::kStateReady;
    if (faulted()) s |= ps::kStateFault;
    if (finished_) s |= ps::kStateFinished;
    if (image_degraded_) s |= ps::kStateImageDegraded;
    return s;
}

void ReaderService::setCameraOk(bool ok) {
    if (camera_ok_.exchange(ok) != ok) publishFlags();
}

server::CaptureState ReaderService::captureState() const {
    if (finished_) return server::CaptureState::Finished;
    return camera_ok_ ? server::CaptureState::Reading : server::CaptureState::Lost;
}

void ReaderService::noteSkipped(const server::GrabResult& g) {
    skipped_frames_ += g.skipped;
    skips_unreported_ += g.skipped;
    skip_unreported_ = g.error;
    {
        const std::lock_guard lock(camera_problem_mutex_);
        last_skipped_ = {{"time_ms", nowMs()}, {"what", logText(g.error, 2048)}};
    }
    if (modbus_) modbus_->updateCounters(counters()); // the register moves without a result
    reportSkipped();
}

// The first skip at once, then at most one event every 10 s for those since: a camera sending
// only corrupt frames gives one warning every 10 s, not 60 a second.
void ReaderService::reportSkipped() {
    if (skips_unreported_ == 0) return;
    const auto now = std::chrono::steady_clock::now();
    if (skips_reported_at_ && now - *skips_reported_at_ < std::chrono::seconds(10)) return;
    const std::string count =
        skips_unreported_ == 1 ? std::string("1 frame") : std::to_string(skips_unreported_) + " frames";
    const std::string since = skips_reported_at_ ? " since the last warning" : "";
    logEvent(server::EventLevel::Warning, "camera",
             source_id_ + ": " + count + " skipped" + since + " (" + std::to_string(skipped_frames_.load()) +
                 " since start), the last: " + skip_unreported_);
    skips_reported_at_ = now;
    skips_unreported_ = 0;
    skip_unreported_.clear();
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
                        skipped_frames_.load(), mb.clients, ss.active, ss.results_sent, ss.results_dropped);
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
    stopping_ = true;
    if (notifier_) notifier_->stopping();
    watchdog_timer_.cancel();
    status_timer_.cancel();
    housekeeping_timer_.cancel();
    registry_timer_.cancel();
    if (end_timer_) end_timer_->cancel();
    if (web_) web_->stop(); // before the store: its handlers use it
    if (capture_.joinable()) capture_.join();
    registry_.reset(); // joins its warm-up thread
    if (source_) source_->close();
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
        const server::ResultPtr last = bus_.latest(source_id_);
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
