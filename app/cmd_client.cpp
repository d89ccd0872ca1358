#include "app/cmd_client.hpp"

#include <algorithm>
#include <charconv>
#include <cmath>
#include <cstdio>
#include <iostream>
#include <memory>
#include <vector>

#include <nlohmann/json.hpp>

#include "app/cli_support.hpp"
#include "app/cli_text.hpp"
#include "client/stream_client.hpp"
#include "core/detect/detection.hpp"

namespace fima::app {
namespace {

namespace ps = protocol::stream;

struct ClientOptions {
    std::string address;
    bool json = false;
    long long count = 0;  // 0: until interrupted
    double timeout_s = 5; // connect, and the longest wait for a frame
    bool heartbeats = false;
    std::vector<int> cameras; // --camera: 1.. (none: every camera)
    int protocol_version = ps::kVersion;
};

// The detector's names ("dm+aruco", "dmbox", "ids+registry", "tracked", "dm-joint", "dm+registry"): the two
// enums keep the same numbers (tests/server/test_reader_result_from_frame.cpp).
std::string_view readByName(protocol::ReadBy r) {
    if (static_cast<int>(r) > static_cast<int>(detect::ReadBy::RegistrySymbol)) return "unknown";
    return detect::readByName(static_cast<detect::ReadBy>(r));
}

// HEARTBEAT's reader state (docs/protocol.md §4.4).
nlohmann::json readerStateJson(std::uint16_t s) {
    return {{"ready", (s & ps::kStateReady) != 0},
            {"fault", (s & ps::kStateFault) != 0},
            {"finished", (s & ps::kStateFinished) != 0},
            {"image_degraded", (s & ps::kStateImageDegraded) != 0}};
}

std::string readerStateText(std::uint16_t s) {
    std::string t = (s & ps::kStateReady) != 0 ? "ready" : "not ready";
    if ((s & ps::kStateFault) != 0) t += ", fault";
    if ((s & ps::kStateFinished) != 0) t += ", finished";
    if ((s & ps::kStateImageDegraded) != 0) t += ", image degraded";
    return t;
}

// RESULT's timing group (docs/protocol.md §4.3): the reader's state, its clock, the ages.
nlohmann::json timingJson(const ps::ResultTiming& t) {
    nlohmann::json j{{"reader_state", readerStateJson(t.reader_state)},
                     {"clock", protocol::clockSyncName(t.clock)},
                     {"sent_mono_ms", t.sent_mono_ms}};
    j["age_ms"] = t.age_ms == protocol::kAgeUnknown ? nlohmann::json() : nlohmann::json(t.age_ms);
    j["arrival_age_ms"] = t.arrival_age_ms < 0 ? nlohmann::json() : nlohmann::json(t.arrival_age_ms);
    return j;
}

std::string resultLine(const ps::ResultMessage& m, bool several_cameras) {
    const protocol::ReaderResult& r = m.result;
    std::string line;
    if (several_cameras && m.camera) // "rear #41 ..."
        line += m.camera->name + " ";
    line += "#" + std::to_string(r.sequence) + " frame " + std::to_string(r.frame_number) + " t " +
            std::to_string(r.capture_time_ms);
    if (!r.pattern_seen) {
        line += " no pattern";
    } else {
        line += " '" + r.payload + "' ids " + std::to_string(r.id_top_right) + "/" + std::to_string(r.id_bottom_left) +
                " " + std::string(readByName(r.read_by));
    }
    if (r.pose_valid) {
        line += " pose " + fixed(r.x_mm, 1) + " " + fixed(r.y_mm, 1) + " " + fixed(r.z_mm, 1) + " mm rpy " +
                fixed(r.roll_deg, 2) + " " + fixed(r.pitch_deg, 2) + " " + fixed(r.yaw_deg, 2) + " deg";
        if (r.pose_ambiguous) line += " (ambiguous)";
    }
    if (r.docking_valid)
        line += " dock " + fixed(r.dock_x_mm, 1) + " " + fixed(r.dock_y_mm, 1) + " mm " + fixed(r.dock_theta_deg, 2) +
                " deg";
    if ((m.groups & ps::kGroupQuality) != 0) {
        if (r.pose_valid) line += " rms " + fixed(r.rms_px, 3) + " px";
        line += " latency " + fixed(r.latency_ms, 1) + " ms";
    }
    if ((m.groups & ps::kGroupValidity) != 0 && r.pose_status != protocol::kPoseStatusNone) {
        const double sd_mm = std::max({r.sd_x_mm, r.sd_y_mm, r.sd_z_mm});
        const double sd_deg = std::max({r.sd_rx_deg, r.sd_ry_deg, r.sd_rz_deg});
        line += r.pose_valid
                    ? " sd "
                    : std::string(" no pose: ") + std::string(protocol::poseStatusName(r.pose_status)) + ", sd ";
        line += fixed(sd_mm, 2) + " mm " + fixed(sd_deg, 2) + " deg, " + std::to_string(r.corners) + " corners";
    }
    if (m.timing) {
        if (m.timing->arrival_age_ms >= 0) line += " age " + fixed(m.timing->arrival_age_ms, 1) + " ms";
        if (m.timing->reader_state != ps::kStateReady) // say anything but "ready and well"
            line += " (" + readerStateText(m.timing->reader_state) + ")";
    }
    if (m.dropped > 0) line += " [" + std::to_string(m.dropped) + " dropped before]";
    if (m.skipped > 0) line += " [" + std::to_string(m.skipped) + " skipped]";
    return line;
}

nlohmann::json resultJson(const ps::ResultMessage& m) {
    const protocol::ReaderResult& r = m.result;
    nlohmann::json j = {
        {"type", "result"},
        // A version 1 session has no camera fields: its results are camera 1's, unnamed.
        {"camera", m.camera ? m.camera->number : 1},
        {"camera_name", m.camera ? nlohmann::json(m.camera->name) : nlohmann::json()},
        {"sequence", r.sequence},
        {"capture_time_ms", r.capture_time_ms},
        {"frame_number", r.frame_number},
        {"pattern_seen", r.pattern_seen},
        {"pose_valid", r.pose_valid},
        {"docking_valid", r.docking_valid},
        {"pose_ambiguous", r.pose_ambiguous},
        {"read_by", readByName(r.read_by)},
        {"dropped", m.dropped},
        {"skipped", m.skipped},
    };
    if ((m.groups & ps::kGroupIdentity) != 0) {
        j["payload"] = r.payload;
        j["id_top_right"] = r.id_top_right;
        j["id_bottom_left"] = r.id_bottom_left;
        j["submarker_mask"] = r.submarker_mask;
    }
    if ((m.groups & ps::kGroupPose) != 0 && r.pose_valid) {
        j["pose"] = {{"x_mm", r.x_mm},         {"y_mm", r.y_mm},           {"z_mm", r.z_mm},
                     {"roll_deg", r.roll_deg}, {"pitch_deg", r.pitch_deg}, {"yaw_deg", r.yaw_deg}};
    }
    if ((m.groups & ps::kGroupDocking) != 0 && r.docking_valid)
        j["docking"] = {{"x_mm", r.dock_x_mm}, {"y_mm", r.dock_y_mm}, {"theta_deg", r.dock_theta_deg}};
    if ((m.groups & ps::kGroupQuality) != 0) {
        j["rms_px"] = r.rms_px;
        j["latency_ms"] = r.latency_ms;
    }
    if ((m.groups & ps::kGroupValidity) != 0) {
        j["validity"] = {
            {"pose_status", protocol::poseStatusName(r.pose_status)},
            {"corners", r.corners},
            {"sd_mm", {r.sd_x_mm, r.sd_y_mm, r.sd_z_mm}},
            {"sd_deg", {r.sd_rx_deg, r.sd_ry_deg, r.sd_rz_deg}},
            {"docking_sd", {{"x_mm", r.dock_sd_x_mm}, {"y_mm", r.dock_sd_y_mm}, {"theta_deg", r.dock_sd_theta_deg}}},
            {"image_white", r.image_white},
            {"image_noise", r.image_noise}};
    }
    if (m.timing) j["timing"] = timingJson(*m.timing);
    if (m.counters) {
        const auto& c = *m.counters;
        j["counters"] = {{"reads", c.reads},
                         {"no_reads", c.no_reads},
                         {"dropped_frames", c.dropped_frames},
                         {"fps", c.fps},
                         {"latency_ms_p50", c.latency_ms_p50},
                         {"latency_ms_p99", c.latency_ms_p99},
                         {"uptime_s", c.uptime_s},
                         {"skipped_frames", c.skipped_frames}};
    }
    return j;
}

int runClient(const ClientOptions& opt) {
    const auto where = parseHostPort(opt.address, ps::kDefaultPort);
    if (!where) {
        printError(where.error().message);
        return kExitUsage;
    }
    if (!std::isfinite(opt.timeout_s) || opt.timeout_s <= 0 || opt.timeout_s > 3600) {
        printError("--timeout must be a number of seconds above 0 and at most 3600");
        return kExitUsage;
    }
    if (opt.count < 0) {
        printError("--count must be 0 (no limit) or more");
        return kExitUsage;
    }
    ps::StreamClientOptions options;
    options.connect_timeout = std::chrono::milliseconds(static_cast<long long>(std::ceil(opt.timeout_s * 1000)));
    options.receive_timeout = options.connect_timeout;
    options.name = "fima client";
    options.max_version = static_cast<std::uint8_t>(opt.protocol_version);
    std::uint32_t cameras = 0;
    for (int k : opt.cameras)
        cameras |= 1U << static_cast<unsigned>(k - 1);
    ps::StreamClient client(options);
    if (auto e = client.connect(where->host, where->port)) {
        printError(e->message);
        return kExitFailure;
    }
    if (auto e = client.subscribe(ps::Subscribe{0, ps::kAllGroups, cameras})) {
        printError(e->message);
        return kExitFailure;
    }
    const auto& names = client.serverHello().cameras;
    if (!opt.json) {
        std::string which;
        for (std::size_t k = 0; names.size() > 1 && k < names.size(); ++k) // one camera: as before
            which += (k == 0 ? ", cameras " : ", ") + std::to_string(k + 1) + " " + names[k];
        std::cout << "connected to " << where->host << ":" << where->port << " (" << client.serverHello().name
                  << ", protocol version " << int{client.version()} << which << ")" << std::endl;
    }
    long long results = 0;
    while (opt.count == 0 || results < opt.count) {
        auto event = client.receive();
        if (auto* e = std::get_if<ps::ClientError>(&event)) {
            printError(e->message);
            return kExitFailure;
        }
        if (auto* h = std::get_if<ps::Heartbeat>(&event)) {
            if (opt.heartbeats) {
                if (opt.json) {
                    nlohmann::json j{
                        {"type", "heartbeat"}, {"time_ms", h->time_ms}, {"dropped_total", h->dropped_total}};
                    if (h->reader_state) j["reader_state"] = readerStateJson(*h->reader_state);
                    if (h->clock) j["clock"] = protocol::clockSyncName(*h->clock);
                    if (!h->camera_states.empty()) {
                        j["cameras"] = nlohmann::json::array();
                        for (std::size_t k = 0; k < h->camera_states.size(); ++k)
                            j["cameras"].push_back(
                                {{"camera", k + 1}, {"state", readerStateJson(h->camera_states[k])}});
                    }
                    std::cout << j.dump() << std::endl;
                } else {
                    std::cout << "heartbeat t " << h->time_ms << " dropped " << h->dropped_total
                              << (h->reader_state ? " " + readerStateText(*h->reader_state) : std::string())
                              << std::endl;
                }
            }
            continue;
        }
        const auto& m = std::get<ps::ResultMessage>(event);
        std::cout << (opt.json ? resultJson(m).dump() : resultLine(m, names.size() > 1)) << std::endl;
        ++results;
    }
    client.close();
    return kExitOk;
}

} // namespace

Expected<HostPort> parseHostPort(const std::string& text, std::uint16_t default_port) {
    HostPort out;
    std::string port_text;
    if (!text.empty() && text.front() == '[') {
        const auto close = text.find(']');
        if (close == std::string::npos) return invalidArgument("'" + text + "': missing ']' after an IPv6 address");
        out.host = text.substr(1, close - 1);
        const std::string rest = text.substr(close + 1);
        if (!rest.empty()) {
            if (rest.front() != ':') return invalidArgument("'" + text + "': expected ':PORT' after ']'");
            port_text = rest.substr(1);
            if (port_text.empty()) return invalidArgument("'" + text + "': empty port");
        }
    } else {
        const auto colon = text.rfind(':');
        if (colon != std::string::npos && text.find(':') != colon)
            return invalidArgument("'" + text + "': an IPv6 address goes in brackets, e.g. [::1]:5020");
        out.host = text.substr(0, colon);
        if (colon != std::string::npos) {
            port_text = text.substr(colon + 1);
            if (port_text.empty()) return invalidArgument("'" + text + "': empty port");
        }
    }
    if (out.host.empty()) return invalidArgument("'" + text + "': no host (expected HOST[:PORT])");
    out.port = default_port;
    if (!port_text.empty()) {
        unsigned value = 0;
        const auto [end, ec] = std::from_chars(port_text.data(), port_text.data() + port_text.size(), value);
        if (ec != std::errc() || end != port_text.data() + port_text.size() || value < 1 || value > 65535)
            return invalidArgument("'" + text + "': port '" + port_text + "' is not a number from 1 to 65535");
        out.port = static_cast<std::uint16_t>(value);
    }
    return out;
}

void addClientCommand(CLI::App& app, int& exit_code) {
    auto opt = std::make_shared<ClientOptions>();
    auto* cmd = app.add_subcommand("client", "Connect to a reader's binary stream and print its results");
    cmd->footer("One line per result (or one JSON object per line with --json). Exit codes: 0 --count results "
                "received; 1 connection refused, timed out, closed, or a protocol error; 2 bad options.");
    cmd->add_option("address", opt->address, "HOST[:PORT] of the reader (port 5020 by default; [::1]:5020 for IPv6)")
        ->required();
    cmd->add_flag("--json", opt->json, "One JSON object per result per line");
    cmd->add_option("--count", opt->count, "Stop after this many results (0: until interrupted)")
        ->capture_default_str();
    cmd->add_option("--timeout", opt->timeout_s, "Seconds to wait for the connection, and for each frame")
        ->capture_default_str();
    cmd->add_flag("--heartbeats", opt->heartbeats, "Print the server's HEARTBEATs too");
    cmd->add_option("--camera", opt->cameras,
                    "Only this camera's results (1.., repeated for several; default: every camera the reader runs)")
        ->check(CLI::Range(1, 32))
        ->allow_extra_args(false);
    cmd->add_option("--protocol-version", opt->protocol_version,
                    "The newest protocol version to speak: 2 (cameras named), or 1 (as a client from before them)")
        ->check(CLI::Range(1, static_cast<int>(ps::kVersion)))
        ->capture_default_str();
    cmd->callback([opt, &exit_code] { exit_code = runClient(*opt); });
}

} // namespace fima::app
