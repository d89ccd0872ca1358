// ReaderService's MQTT publisher (server/fleet/fleet_publisher.hpp): made at start when a broker is
// set, fed the same health, faults and counters as /api/status and the Modbus registers.
#include <unistd.h>

#include <array>

#include "app/reader_service.hpp"
#include "app/version.hpp"
#include "server/fleet/mqtt_names.hpp"
#include "web/read_rate.hpp"

namespace fima::app {

Status ReaderService::startFleet() {
    if (options_.mqtt) { // the command line's: refused at once, before anything is sent
        if (auto url = fleet::parseBrokerUrl(*options_.mqtt); !url)
            return invalidArgument("--mqtt: " + url.error().message);
    }
    auto settings = store_->settings();
    const server::SettingMap effective = settings ? *settings : server::defaultSettings();
    std::array<char, 256> host{};
    if (::gethostname(host.data(), host.size() - 1) != 0) host[0] = '\0';
    auto options = fleet::fleetOptionsFromSettings(effective, options_.mqtt, host.data());
    if (!options) {
        fleet_problem_ = options.error().message;
        logEvent(server::EventLevel::Error, "mqtt", "MQTT off: " + fleet_problem_);
        return Done{};
    }
    if (!*options) return Done{}; // no broker: MQTT off
    fleet::FleetOptions& o = **options;
    o.node.version = kVersion;
    o.node.cameras = static_cast<int>(cameras_.size());
    for (const auto& c : cameras_)
        o.cameras.push_back({c->number, fleet::sanitizeSparkplugId(c->name)});
    auto publisher = fleet::FleetPublisher::create(
        std::move(o), bus_, [this] { return fleetSnapshot(); },
        [this](bool warning, const std::string& text) {
            logEvent(warning ? server::EventLevel::Warning : server::EventLevel::Info, "mqtt", text);
        });
    if (!publisher) {
        fleet_problem_ = publisher.error().message;
        logEvent(server::EventLevel::Error, "mqtt", "MQTT off: " + fleet_problem_);
        return Done{};
    }
    fleet_ = std::move(*publisher);
    fleet_->start();
    return Done{};
}

// The values of /api/status (webStatus, cameraStatus) and the Modbus status word, taken the same way.
fleet::ReaderSnapshot ReaderService::fleetSnapshot() const {
    fleet::ReaderSnapshot s;
    s.uptime_s = counters(first()).uptime_s;
    s.clock = std::string(protocol::clockSyncName(clock_sync_.current()));
    if (store_) {
        const server::StoreCondition sc = store_->condition();
        const bool failed = sc.health == server::StoreHealth::Ok && housekeeping_ && housekeeping_->storeFault();
        s.store_fault = housekeeping_ && housekeeping_->storeFault();
        s.store_state = failed ? "write_failed" : server::storeHealthName(sc.health);
    }
    for (const auto& c : cameras_) {
        fleet::CameraSnapshot& cs = s.cameras.emplace_back();
        cs.number = c->number;
        cs.name = c->name;
        const server::ReaderHealth h = health(*c);
        cs.ready = h.ready;
        cs.fault = h.fault;
        cs.finished = h.finished;
        cs.image_degraded = h.image_degraded;
        cs.camera_fault = c->capture && !c->capture->cameraOk();
        cs.light_fault = c->light_fault;
        cs.calibration_mismatch = c->calibration_mismatch;
        cs.light_on = c->capture && c->capture->lightOn();
        {
            const std::lock_guard lock(c->mutex);
            cs.pose_unavailable = !c->pose_problem.empty();
        }
        cs.counters = counters(*c);
        cs.read_ratio = web::ReadCounts{cs.counters.reads, cs.counters.no_reads}.rate();
    }
    return s;
}

} // namespace fima::app
