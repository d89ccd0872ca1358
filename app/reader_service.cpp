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
#include "server/camera/camera_list.hpp"
#include "server/camera/simulated_camera.hpp"
#include "server/net/reader_result_from_frame.hpp"
#include "server/service/camera_selection.hpp"
#include "server/service/intrinsics.hpp"
#include "server/service/reader_health.hpp"
#include "web/read_rate.hpp"

namespace fima::app {
namespace setting = server::setting;
namespace {

// What a camera's lines begin with: nothing for a reader of one camera, "camera 2: " for several.
std::string prefix(const std::string& label) { return label == "camera" ? std::string() : label + ": "; }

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
            server::Housekeeping::Counts total; // the reader's totals, every camera together
            for (const auto& c : cameras_) {
                const server::StreamStats st = pipeline_->stats(c->stream);
                total.stream.emitted += st.emitted;
                total.stream.reads += st.reads;
                total.stream.no_reads += st.no_reads;
                total.stream.valid_poses += st.valid_poses;
                total.stream.dropped += st.dropped;
                total.skipped_frames += c->capture ? c->capture->skippedFrames() : 0;
            }
            return total;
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

    if (auto s = openCameras(); !s) return s.error();

    server::PipelineOptions po;
    po.workers = options_.workers;
    po.detector.id_count = store_->get(setting::kDetectorIdCount);
    po.detector.max_hamming = store_->get(setting::kDetectorMaxHamming);
    po.detector.min_marker_side_px = store_->get(setting::kDetectorMinMarkerSidePx);
    pipeline_ = std::make_unique<server::FramePipeline>(po, bus_);
    for (const auto& c : cameras_) {
        server::StreamConfig sc;
        sc.name = c->name;
        sc.camera_number = c->number;
        sc.pose.pattern_size_mm = store_->get(setting::kPatternSizeMm);
        loadPoseRule(sc.pose, c->number);
        sc.pose.tracks.enabled = store_->get(setting::kDetectorTrackedReads);
        sc.pose.tracks.max_frames = store_->get(setting::kDetectorTrackMaxFrames);
        c->pose_base = sc.pose;
        c->stream = pipeline_->addStream(sc);
        updatePose(*c); // the intrinsics, for the camera's format
    }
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
    mo.cameras = static_cast<int>(cameras_.size());
    server::ModbusCallbacks cb;
    cb.clock_sync = [this] { return clock_sync_.current(); };
    cb.light = [this](std::size_t camera, bool on) {
        if (camera >= cameras_.size()) return;
        Camera& c = *cameras_[camera];
        c.capture->setLightOn(on);
        publishFlags(c);
        spdlog::info("modbus: {} light {}", c.label, on ? "on" : "off");
    };
    modbus_ = std::make_unique<server::ModbusServer>(mo, cb);
    if (auto s = modbus_->start(); !s) return s.error();
    publishFlags(); // before the first result: a camera that did not open is a fault at once
    modbus_feed_ = bus_.subscribe(
        4 * cameras_.size(), [this] { boost::asio::post(io_, [this] { feedModbus(); }); }, server::Pixels::Drop);
    if (auto s = startStream(bind_stream, stream_port); !s) return s.error();
    noteStartedSettings();
    read_rate_ = std::make_unique<web::ReadRateWatch>(static_cast<int>(cameras_.size()));
    const int web_port = options_.web_port.value_or(store_->get(setting::kWebPort));
    if (auto s = startWeb(bind_web, web_port); !s) return s.error();
    if (auto s = startRecorders(); !s) return s.error();
    if (auto s = startFleet(); !s) return s.error();
    // The fleet's marker registry: the retained document on fleet.registry_topic applied to the store
    // (the registry watcher hands it to the detector); its version held is in status even without MQTT.
    if (const std::string topic = store_->get(setting::kFleetRegistryTopic); !topic.empty()) {
        fleet_registry_ = std::make_unique<fleet::FleetRegistrySync>(
            *store_, "mqtt topic " + topic,
            [this](server::EventLevel level, const std::string& source, const std::string& text) {
                logEvent(level, source, text);
            });
        if (fleet_) {
            fleet_->subscribe(topic,
                              [sync = fleet_registry_.get()](std::string_view payload) { sync->onDocument(payload); });
        } else {
            logEvent(server::EventLevel::Warning, "fleet",
                     "fleet.registry_topic is '" + topic + "' but MQTT is off: the registry stays the one held");
        }
    }

    for (const auto& c : cameras_) {
        c->control_feed = bus_.subscribe(2, {}, server::Pixels::Keep, server::CameraSet::only(c->number));
        c->capture->start();
    }
    scheduleStatus();
    scheduleHousekeeping();
    watchRegistry();
    if (options_.run_for_s) {
        end_timer_.emplace(io_, std::chrono::milliseconds(static_cast<long>(*options_.run_for_s * 1000)));
        end_timer_->async_wait([this](const boost::system::error_code& e) {
            if (!e) io_.stop();
        });
    }
    std::string serving = "serving: ";
    for (const auto& c : cameras_) {
        serving += cameras_.size() == 1
                       ? "camera " + c->capture->id()
                       : "camera " + std::to_string(c->number) + " " + c->name + " (" + c->capture->id() + ")";
        serving += ", ";
    }
    serving += "Modbus " + bind_modbus + ":" + std::to_string(modbus_->port()) + ", stream " + bind_stream + ":" +
               std::to_string(streamPort()) + ", web " +
               (webPort() == 0  ? "not served (HTTPS cannot start: see the error above)"
                : web_->https() ? "https://" + bind_web + ":" + std::to_string(webPort())
                                : "http://" + bind_web + ":" + std::to_string(webPort()));
    logEvent(server::EventLevel::Info, "service", serving);
    if (!notifier_->ready(serving)) spdlog::warn("systemd: cannot send READY=1 to NOTIFY_SOCKET");
    startWatchdog();
    return Done{};
}

Status ReaderService::startRecorders() {
    if (!options_.recordings || options_.recordings->empty()) return Done{};
    for (const auto& c : cameras_) {
        server::RecorderOptions ro;
        // One camera records into the folder itself, as before several; each of several into
        // its own sub-folder by name (a replay plays one camera).
        ro.directory = cameras_.size() == 1 ? std::filesystem::path(*options_.recordings)
                                            : std::filesystem::path(*options_.recordings) / c->name;
        ro.cameras = server::CameraSet::only(c->number);
        ro.save_on_no_read = true;
        ro.calibration = c->calibration_file; // a replay of a recording gives the same poses
        ro.max_bytes = static_cast<std::uint64_t>(store_->get(setting::kRecordingsMaxMb)) << 20;
        ro.keep_free_bytes = static_cast<std::uint64_t>(store_->get(setting::kRecordingsKeepFreeMb)) << 20;
        if (cameras_.size() > 1) ro.max_bytes /= cameras_.size(); // the budget shared
        auto rec = server::FrameRecorder::create(ro, bus_);
        if (!rec) return rec.error();
        c->recorder = std::move(*rec);
        if (const auto removed = c->recorder->stats().partials_removed; removed > 0)
            logEvent(server::EventLevel::Warning, "recorder",
                     std::to_string(removed) + " recording(s) left half-saved by an interrupted save removed from " +
                         ro.directory.string());
    }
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
            std::vector<server::LivenessSample> samples;
            for (const auto& c : cameras_) {
                const auto st = pipeline_->stats(c->stream);
                server::LivenessSample& sample = samples.emplace_back();
                sample.now = std::chrono::steady_clock::now();
                sample.capture_heartbeat = c->capture->heartbeat();
                sample.capture = c->capture->state();
                sample.last_frame = c->capture->lastFrame();
                sample.emitted = st.emitted;
                sample.pending = st.waiting + st.in_flight;
            }
            return samples;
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
    // Version 2 names the cameras; a version 1 session gets camera 1's results (docs/protocol.md).
    for (const auto& c : cameras_)
        so.cameras.push_back(c->name);
    so.counters = [this](int camera) { return counters(cameraNumbered(camera)); };
    so.reader_state = [this](int camera) { return server::streamReaderState(health(cameraNumbered(camera))); };
    so.clock_sync = [this] { return clock_sync_.current(); };
    stream_server_ = std::make_unique<server::StreamServer>(
        io_, bus_, boost::asio::ip::tcp::endpoint(address, static_cast<unsigned short>(port)), so);
    return stream_server_->start();
}

Status ReaderService::startWeb(const std::string& bind, int port) {
    WebUiOptions o;
    o.bind = bind;
    o.port = port;
    o.stream = first().name;
    for (const auto& c : cameras_)
        o.cameras.push_back(c->name);
    // The no-read images kept with the recordings (docs/server.md "No-read images").
    if (options_.recordings && !options_.recordings->empty())
        o.no_read_dir = (std::filesystem::path(*options_.recordings) / "no-reads").string();
    o.status = [this] { return webStatus(); };
    o.metrics = [this] { return metrics(); };
    // Each hook names its camera (1..N, the web API checked it): settings and a new format go to
    // that camera's capture loop (the reader's keys to every camera's), a calibration changed
    // marks that camera's pose (camera 0: every camera's, after a restore).
    o.apply_settings = [this](int camera, const server::SettingMap& changed) { queueLiveSettings(camera, changed); };
    o.change_camera_format = [this](int camera, int width, int height, double fps) {
        return cameraNumbered(camera).capture->changeFormat(width, height, fps);
    };
    o.calibration_changed = [this](int camera) {
        for (const auto& c : cameras_)
            if (camera == 0 || c->number == camera) c->calibration_dirty = true;
    };
    o.log_event = [this](server::EventLevel level, const std::string& source, const std::string& message) {
        logEvent(level, source, message);
    };
    o.https = options_.https || store_->get(setting::kWebHttps);
    o.tls = {store_->get(setting::kWebTlsCertificate), store_->get(setting::kWebTlsKey)};
    o.tls_self_signed = web::selfSignedFiles(options_.db);
    // What this run uses (fixed at start), its restart, and the read-rate watch (docs/http-api.md "Settings").
    o.service_settings.running = [this](int camera) -> std::optional<web::RunningSettings> {
        if (camera < 1 || static_cast<std::size_t>(camera) > started_settings_.size()) return std::nullopt;
        return web::RunningSettings{started_settings_[static_cast<std::size_t>(camera - 1)], overrides_};
    };
    o.service_settings.restart = [this] { requestRestart(); };
    o.service_settings.watch_read_rate = [this](int camera, const server::SettingMap& previous,
                                                const server::SettingMap& changed) {
        read_rate_->changed(camera, std::chrono::steady_clock::now(), previous, changed);
    };
    o.service_settings.read_rate_warnings = [this] {
        nlohmann::json list = nlohmann::json::array();
        for (const auto& w : read_rate_->warnings())
            list.push_back(web::toJson(w));
        return list;
    };
    std::error_code ec;
    const auto store_path = std::filesystem::absolute(options_.db, ec);
    if (!ec) o.setup_code_file = (store_path.parent_path() / "setup-code").string();
    web_ = std::make_unique<WebUi>(io_, *store_, bus_, std::move(o));
    return web_->start();
}

// One camera's part of /api/status (docs/http-api.md): its source, rates, health and problems.
nlohmann::json ReaderService::cameraStatus(const Camera& c) const {
    const protocol::ReaderCounters counts = counters(c);
    const server::CaptureLoop& capture = *c.capture;
    const server::CaptureState state = capture.state();
    const server::CaptureFormat format = capture.format();
    const cv::Size frame = capture.frameSize();
    const server::ReaderHealth h = health(c);
    nlohmann::json j{{"number", c.number},
                     {"name", c.name},
                     {"camera", capture.id()},
                     {"camera_ok", capture.cameraOk()},
                     {"camera_state", state == server::CaptureState::Reading
                                          ? "reading"
                                          : (state == server::CaptureState::Finished ? "finished" : "lost")},
                     {"ready", h.ready},
                     {"fault", h.fault},
                     {"skipped_frames", counts.skipped_frames},
                     {"light_on", capture.lightOn()},
                     {"fps", counts.fps},
                     {"latency_ms_p50", counts.latency_ms_p50},
                     {"latency_ms_p99", counts.latency_ms_p99},
                     {"reads", counts.reads},
                     {"no_reads", counts.no_reads},
                     {"dropped_frames", counts.dropped_frames},
                     {"exposure_us", capture.exposureUs()},
                     {"camera_format", {{"width", format.width}, {"height", format.height}, {"fps", format.fps}}},
                     {"frame_size", {{"width", frame.width}, {"height", frame.height}}},
                     {"calibration_mismatch", c.calibration_mismatch.load()},
                     {"last_skipped", capture.lastSkipped()}};
    const auto text_or_null = [](const std::string& s) { return s.empty() ? nlohmann::json() : nlohmann::json(s); };
    const std::string problem = capture.problem();
    j["camera_problem"] = state != server::CaptureState::Lost ? nlohmann::json() : text_or_null(problem);
    const std::lock_guard lock(c.mutex);
    j["image_degraded"] = !c.image_problem.empty();
    j["image_problem"] = text_or_null(c.image_problem);
    j["pose_ok"] = c.pose_problem.empty();
    j["pose_problem"] = text_or_null(c.pose_problem);
    const auto brightness = capture.lightBrightness();
    j["light"] = {{"driver", c.light_driver},
                  {"id", c.light_id},
                  {"ok", c.light_problem.empty()},
                  {"problem", text_or_null(c.light_problem)},
                  {"brightness", brightness ? nlohmann::json(*brightness) : nlohmann::json()}};
    return j;
}

nlohmann::json ReaderService::webStatus() const {
    // Camera 1's fields at the top, as with one camera; every camera's in "cameras".
    nlohmann::json j = cameraStatus(first());
    j.erase("number");
    j.erase("name");
    j.erase("ready");
    j.erase("fault");
    j["cameras"] = nlohmann::json::array();
    for (const auto& c : cameras_)
        j["cameras"].push_back(cameraStatus(*c));
    j["uptime_s"] = counters(first()).uptime_s;
    j["clock"] = protocol::clockSyncName(clock_sync_.current());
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
    if (modbus_) j["modbus_clients"] = modbus_->stats().clients;
    if (stream_server_) j["stream_clients"] = stream_server_->stats().active;
    j["mqtt"] = fleet_ ? fleet_->status()
                       : nlohmann::json{{"state", "off"},
                                        {"last_error",
                                         fleet_problem_.empty() ? nlohmann::json() : nlohmann::json(fleet_problem_)}};
    if (fleet_registry_) j["fleet_registry"] = fleet_registry_->status();
    if (web_) {
        const auto ws = web_->stats();
        j["web"] = {{"viewers", ws.viewers}, {"frames_sent", ws.frames_sent}, {"frames_dropped", ws.frames_dropped}};
    }
    return j;
}

// Values stored for `camera` (the web UI's settings of a camera, docs/store.md "Several cameras"):
// that camera takes them all, the others the reader's only (their own camera, light and docking
// values are theirs).
void ReaderService::queueLiveSettings(int camera, const server::SettingMap& changed) {
    server::SettingMap shared;
    for (const auto& [key, value] : changed) {
        const server::SettingSpec* spec = server::findSetting(key);
        if (spec != nullptr && !spec->per_camera) shared.emplace(key, value);
    }
    for (const auto& c : cameras_) {
        const server::SettingMap& its = c->number == camera ? changed : shared;
        if (!its.empty()) c->capture->queueSettings(its);
    }
    if (auto level = server::findValue(changed, setting::kLogLevel); level && *level) {
        if (auto l = server::parseEventLevel(**level)) min_log_level_ = *l;
    }
}

// On a capture thread, after its capture loop applied what the web UI stored live.
void ReaderService::liveSettingsApplied(Camera& c, const server::SettingMap& changed) {
    // What loadPoseRule reads.
    static constexpr std::array kPoseRule{setting::kPoseMaxPositionSdMm.name,  setting::kPoseMaxRotationSdDeg.name,
                                          setting::kPoseMaxRmsPx.name,         setting::kPoseMinCorners.name,
                                          setting::kPoseMinSpread.name,        setting::kPoseMaxAmbiguityDeg.name,
                                          setting::kDockingMaxXSdMm.name,      setting::kDockingMaxYSdMm.name,
                                          setting::kDockingMaxThetaSdDeg.name, setting::kDockingGeometry.name};
    const bool rule = std::any_of(kPoseRule.begin(), kPoseRule.end(),
                                  [&](std::string_view key) { return changed.find(key) != changed.end(); });
    if (rule) {
        loadPoseRule(c.pose_base, c.number);
        updatePose(c);
    }
    logEvent(server::EventLevel::Info, "web",
             prefix(c.label) + "settings applied live: " + nlohmann::json(changed).dump());
}

// The validity rule, the docking limits and the docking geometry from the store (docs/pose.md).
void ReaderService::loadPoseRule(server::PoseConfig& pc, int camera) const {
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
    // Where this camera sits on the robot: its own (docs/store.md "Several cameras").
    if (auto g = pose::dockingGeometryFromJson(store_->get(setting::kDockingGeometry, camera))) pc.docking = *g;
}

// The pose's intrinsics for the camera's format now: at start, after a format change, a reopen or
// a calibration activated.
void ReaderService::updatePose(Camera& c) {
    server::IntrinsicsSources sources;
    sources.replay_calibration = c.replay_calibration;
    if (!c.replay_calibration) {
        if (auto active = store_->activeCalibration(c.number); active && *active) sources.active = **active;
    }
    if (c.sim != nullptr) sources.simulated = c.sim->model();
    sources.image_size = c.capture->imageSize();
    const server::IntrinsicsChoice choice = server::chooseIntrinsics(sources);
    server::PoseConfig pc = c.pose_base;
    pc.camera = choice.camera;
    if (choice.image_size) pc.image_size = choice.image_size;
    pipeline_->setPoseConfig(c.stream, pc);
    c.calibration_file = choice.calibration_file;
    if (c.recorder) c.recorder->setCalibration(choice.calibration_file);
    c.calibration_mismatch = choice.mismatch;
    const std::string& problem = choice.problem;
    bool changed = false;
    {
        const std::lock_guard lock(c.mutex);
        changed = problem != c.pose_problem;
        c.pose_problem = problem;
    }
    const std::string who = prefix(c.label);
    if (changed && !problem.empty()) logEvent(server::EventLevel::Warning, "calibration", who + problem);
    if (changed && problem.empty()) logEvent(server::EventLevel::Info, "calibration", who + "poses are computed again");
}

Status ReaderService::openCameras() {
    std::vector<std::string> items = options_.cameras;
    const bool stored = items.empty();
    if (stored) {
        const std::string device = store_->get(setting::kCameraDevice);
        items.push_back(device.empty() ? "sim" : device);
    }
    auto list =
        server::parseCameraList(items, stored ? server::CameraSpecForm::Stored : server::CameraSpecForm::CommandLine);
    if (!list) return invalidArgument((stored ? "camera.device: " : "--camera: ") + list.error().message);
    for (const server::CameraEntry& e : *list) {
        auto c = std::make_unique<Camera>();
        c->number = e.number;
        c->name = e.name;
        c->label = list->size() == 1 ? "camera" : "camera " + std::to_string(e.number);
        if (auto s = openCamera(*c, e.spec); !s) {
            return list->size() == 1 ? s : invalidArgument(c->label + " (" + c->name + "): " + s.error().message);
        }
        cameras_.push_back(std::move(c));
    }
    return Done{};
}

Status ReaderService::openCamera(Camera& c, const std::string& spec) {
    server::CameraRequest request;
    request.camera = spec;
    request.replay_real_time = options_.replay_real_time;
    request.replay_loop = options_.replay_loop;
    request.replay_cache_bytes = static_cast<std::uint64_t>(options_.replay_cache_mb) << 20;
    request.number = c.number;
    auto setup = server::selectCamera(
        request, *store_, [this, &c](server::EventLevel level, const std::string& source, const std::string& message) {
            logEvent(level, source, prefix(c.label) + message);
        });
    if (!setup) return setup.error();
    c.light_driver = setup->light_driver;
    if (!setup->light_problem.empty()) {
        {
            const std::lock_guard lock(c.mutex);
            c.light_problem = setup->light_problem;
        }
        c.light_fault = true;
    }
    c.light = std::move(setup->light);
    if (c.light) c.light_id = c.light->id();
    c.sim = setup->simulated;
    c.replay_calibration = std::move(setup->replay_calibration);
    if (c.replay_calibration)
        logEvent(server::EventLevel::Info, "calibration", prefix(c.label) + "using the replay's own calibration.json");

    server::CaptureLoopOptions options;
    options.replay = setup->replay;
    options.exit_at_end = options_.exit_at_end;
    server::CaptureLoopHooks hooks;
    hooks.submit = [this, &c](server::Frame frame) { pipeline_->submit(c.stream, std::move(frame)); };
    hooks.drain = [this] { pipeline_->drain(); };
    hooks.newest_result = [&c] { return c.control_feed ? c.control_feed->tryPop() : nullptr; };
    hooks.flags_changed = [this, &c] { publishFlags(c); };
    hooks.format_changed = [this, &c] { updatePose(c); };
    hooks.settings_applied = [this, &c](const server::SettingMap& changed) { liveSettingsApplied(c, changed); };
    hooks.each_round = [this, &c] {
        if (c.calibration_dirty.exchange(false)) updatePose(c);
    };
    // With --exit-at-end the service ends when every camera's replay has.
    hooks.ended = [this, &c] {
        c.ended = true;
        boost::asio::post(io_, [this] {
            if (std::all_of(cameras_.begin(), cameras_.end(), [](const auto& k) { return k->ended.load(); }))
                io_.stop();
        });
    };
    hooks.frames_skipped = [this, &c] {
        if (modbus_) // the register moves without a result
            modbus_->updateCameraCounters(static_cast<std::size_t>(c.number - 1), counters(c));
    };
    hooks.log = [this, &c](server::EventLevel level, const std::string& source, const std::string& message) {
        logEvent(level, source, prefix(c.label) + message);
    };
    c.capture =
        std::make_unique<server::CaptureLoop>(std::move(setup->source), c.light.get(), options, std::move(hooks));
    // The stored camera and light settings (docs/store.md); a part refused is logged, the rest applies.
    auto stored = store_->settings(c.number);
    auto settings = stored ? server::captureSettingsFrom(*stored) : Expected<server::CaptureSettings>(stored.error());
    if (!settings && !options.replay) {
        logEvent(server::EventLevel::Warning, "camera",
                 prefix(c.label) + "stored camera settings unusable: " + settings.error().message);
    }
    c.capture->open(settings ? *settings : server::defaultCaptureSettings());
    return Done{};
}

protocol::ReaderCounters ReaderService::counters(const Camera& c) const {
    const auto now = std::chrono::steady_clock::now();
    const std::lock_guard lock(c.counters_mutex);
    // Skips move without results (a camera that gives only corrupt frames): always the latest.
    c.counters_cache.skipped_frames = static_cast<std::uint32_t>(c.capture ? c.capture->skippedFrames() : 0);
    if (now - c.counters_at < std::chrono::milliseconds(100)) return c.counters_cache;
    c.counters_at = now;
    protocol::ReaderCounters& counts = c.counters_cache;
    if (!pipeline_) return counts;
    const auto st = pipeline_->stats(c.stream);
    counts.reads = static_cast<std::uint32_t>(st.reads);
    counts.no_reads = static_cast<std::uint32_t>(st.no_reads);
    counts.dropped_frames = static_cast<std::uint32_t>(st.dropped);
    counts.fps = st.output_fps;
    counts.latency_ms_p50 = st.latency_ms_p50;
    counts.latency_ms_p99 = st.latency_ms_p99;
    counts.uptime_s =
        static_cast<std::uint32_t>(std::chrono::duration_cast<std::chrono::seconds>(now - started_).count());
    return counts;
}

void ReaderService::feedModbus() {
    // The newest result of each camera; every result passes the image alarm, in order.
    std::vector<server::ResultPtr> latest(cameras_.size());
    while (auto r = modbus_feed_->tryPop()) {
        const auto k = static_cast<std::size_t>(r->camera_number - 1);
        if (k >= cameras_.size()) continue;
        watchImage(*cameras_[k], *r);
        cameras_[k]->result_metrics.observe(*r);
        latest[k] = std::move(r);
    }
    if (!modbus_) return;
    for (std::size_t k = 0; k < latest.size(); ++k) {
        if (!latest[k]) continue;
        modbus_->updateCamera(k, server::readerResultFromFrame(*latest[k]), counters(*cameras_[k]));
        publishFlags(*cameras_[k]);
    }
}

// On the io thread, every result of camera `c` in order: the degraded-image alarm (docs/pose.md).
void ReaderService::watchImage(Camera& c, const server::FrameResult& r) {
    server::FrameEvidence e;
    e.quality = r.quality;
    e.marker_in_view =
        !r.detection.patterns.empty() || r.detection.candidates_aruco > 0 || r.detection.candidates_dm > 0;
    e.exposure_at_limit = c.capture->exposureAtLimit();
    const auto change = c.image_monitor.update(e, std::chrono::steady_clock::now());
    if (!change) return;
    c.image_degraded = *change;
    {
        const std::lock_guard lock(c.mutex);
        c.image_problem = *change ? c.image_monitor.reason() : std::string();
    }
    const std::string who = prefix(c.label);
    if (*change) {
        logEvent(server::EventLevel::Warning, "camera",
                 who + "image degraded, no valid pose can come from it: " + c.image_monitor.reason() +
                     " (a failed fill light, a fogged cover, the room dark for a visible-light camera?)");
    } else {
        logEvent(server::EventLevel::Info, "camera", who + "image good again");
    }
    publishFlags(c);
}

// The health rule is server/service/reader_health.hpp's; the inputs are the parts'.
server::ReaderHealth ReaderService::health(const Camera& c) const {
    server::HealthInputs in;
    in.capture = c.capture ? c.capture->state() : server::CaptureState::Lost;
    in.store_fault = housekeeping_ && housekeeping_->storeFault();
    in.calibration_mismatch = c.calibration_mismatch;
    in.light_fault = c.light_fault;
    in.image_degraded = c.image_degraded;
    return server::readerHealth(in);
}

void ReaderService::publishFlags(const Camera& c) {
    if (!modbus_ || !c.capture) return;
    const server::ReaderHealth h = health(c);
    modbus_->setCameraFlags(static_cast<std::size_t>(c.number - 1), h.ready, h.fault, c.capture->lightOn(), h.finished,
                            h.image_degraded);
}

void ReaderService::publishFlags() {
    for (const auto& c : cameras_)
        publishFlags(*c);
}

void ReaderService::scheduleStatus() {
    status_timer_.expires_after(options_.status_interval);
    status_timer_.async_wait([this](const boost::system::error_code& e) {
        if (e || stopped_) return;
        const auto mb = modbus_->stats();
        const auto ss = stream_server_->stats();
        std::string line;
        for (const auto& c : cameras_) {
            const auto st = pipeline_->stats(c->stream);
            if (cameras_.size() > 1) line += fmt::format("{} {}: ", c->label, c->name);
            line += fmt::format("{:.1f} fps, latency p50 {:.1f} ms p99 {:.1f} ms, reads {} no-reads {} dropped {}, "
                                "camera skipped {}; ",
                                st.output_fps, st.latency_ms_p50, st.latency_ms_p99, st.reads, st.no_reads, st.dropped,
                                c->capture->skippedFrames());
        }
        line += fmt::format("Modbus clients {}, stream clients {} (results sent {}, dropped {})", mb.clients, ss.active,
                            ss.results_sent, ss.results_dropped);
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
        if (fleet_registry_) fleet_registry_->poll(); // the fleet's list wins over a restore
        registry_->poll();
        watchReadRates();
        watchRegistry();
    });
}

// The command line wins over the store for this run (start()): the values each camera started
// with, those of the command line in place of the store's.
void ReaderService::noteStartedSettings() {
    overrides_.clear();
    const auto say = [](const std::string& option, const std::string& value) {
        return option + " " + value + " on the command line";
    };
    server::SettingMap forced;
    if (options_.bind) {
        for (const auto key : {setting::kWebBind, setting::kModbusBind, setting::kStreamBind}) {
            forced[std::string(key.name)] = *options_.bind;
            overrides_[std::string(key.name)] = say("--bind", *options_.bind);
        }
    }
    const std::array<std::pair<const std::optional<int>*, server::SettingKey<std::int64_t>>, 3> ports{
        {{&options_.web_port, setting::kWebPort},
         {&options_.modbus_port, setting::kModbusPort},
         {&options_.stream_port, setting::kStreamPort}}};
    for (const auto& [option, key] : ports) {
        if (!*option) continue;
        forced[std::string(key.name)] = **option;
        std::string flag = "--" + std::string(key.name.substr(0, key.name.find('.'))) + "-port";
        overrides_[std::string(key.name)] = say(flag, std::to_string(**option));
    }
    if (!options_.cameras.empty()) {
        std::string list;
        for (const auto& c : options_.cameras)
            list += (list.empty() ? "" : ";") + c;
        forced[std::string(setting::kCameraDevice.name)] = list;
        std::string flags;
        for (const auto& c : options_.cameras)
            flags += (flags.empty() ? "" : " ") + std::string("--camera ") + c;
        overrides_[std::string(setting::kCameraDevice.name)] = flags + " on the command line";
    }
    if (options_.mqtt) {
        forced[std::string(setting::kMqttBroker.name)] = *options_.mqtt;
        overrides_[std::string(setting::kMqttBroker.name)] = say("--mqtt", *options_.mqtt);
    }
    if (options_.https) {
        forced[std::string(setting::kWebHttps.name)] = true;
        overrides_[std::string(setting::kWebHttps.name)] = "--https on the command line";
    }
    started_settings_.clear();
    for (const auto& c : cameras_) {
        auto stored = store_->settings(c->number);
        server::SettingMap values = stored ? *stored : server::defaultSettings();
        for (const auto& [key, value] : forced)
            values[key] = value;
        started_settings_.push_back(std::move(values));
    }
}

void ReaderService::requestRestart() {
    boost::asio::post(io_, [this] {
        if (stopped_ || restart_requested_) return;
        restart_requested_ = true;
        logEvent(server::EventLevel::Info, "service", "restarting (asked from the web UI)");
        // The answer to POST /api/restart is on its way: a moment for it before the listeners close.
        restart_timer_.emplace(io_, std::chrono::milliseconds(300));
        restart_timer_->async_wait([this](const boost::system::error_code& e) {
            if (!e) io_.stop();
        });
    });
}

void ReaderService::watchReadRates() {
    if (!read_rate_ || !pipeline_) return;
    const auto now = std::chrono::steady_clock::now();
    for (const auto& c : cameras_) {
        const server::StreamStats st = pipeline_->stats(c->stream);
        read_rate_->sample(c->number, now, web::ReadCounts{st.reads, st.no_reads});
    }
    for (const web::ReadRateWarning& w : read_rate_->poll(now, nowMs()))
        logEvent(server::EventLevel::Warning, "camera",
                 prefix(cameraNumbered(w.camera).label) + w.text + " (the Camera and light page can revert it)");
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
    if (restart_timer_) restart_timer_->cancel();
    if (fleet_) fleet_->stop(); // DDEATHs and NDEATH (bounded); its snapshot reads the cameras
    if (web_) web_->stop();     // before the store: its handlers use it
    for (const auto& c : cameras_)
        if (c->capture) c->capture->stop(); // joins the capture thread, closes the camera
    registry_.reset();                      // joins its warm-up thread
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
    for (const auto& c : cameras_)
        c->recorder.reset();
    if (store_) {
        std::string last;
        for (const auto& c : cameras_) {
            const server::ResultPtr r = bus_.latest(c->name);
            if (!r) continue;
            last += (last.empty() ? "" : ", ") + (cameras_.size() == 1 ? "#" : c->label + " #") +
                    std::to_string(r->sequence);
        }
        logEvent(server::EventLevel::Info, "service",
                 last.empty() ? "stopped" : "stopped; the last result published: " + last);
    }
    store_.reset();
}

int ReaderService::modbusPort() const { return modbus_ ? modbus_->port() : 0; }

int ReaderService::webPort() const { return web_ ? web_->port() : 0; }

std::size_t ReaderService::streamSessionsAlive() const { return stream_server_ ? stream_server_->sessionsAlive() : 0; }

int ReaderService::streamPort() const { return stream_server_ ? stream_server_->localEndpoint().port() : 0; }

} // namespace fima::app
