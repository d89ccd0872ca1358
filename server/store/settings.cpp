#include "server/store/settings.hpp"

#include <arpa/inet.h>

#include <algorithm>
#include <array>
#include <cctype>
#include <cmath>

#include "core/marker/marker_ids.hpp"
#include "core/pose/docking.hpp"
#include "server/camera/camera_list.hpp"
#include "server/fleet/mqtt_names.hpp"
#include "server/store/store_internal.hpp"

namespace fima::server {
namespace {

using nlohmann::json;

// One camera or several, `[NAME=]SPEC` separated by ';' (server/camera/camera_list.hpp).
Expected<json> checkCameraDevice(const json& value) {
    const auto& s = value.get_ref<const std::string&>();
    if (auto list = parseCameraList({s}, CameraSpecForm::Stored); !list) return list.error();
    return value;
}

// A GPIO chip as libgpiod names it: gpiochipN, /dev/gpiochipN, a number or a label.
Expected<json> checkGpioChip(const json& value) {
    const auto& s = value.get_ref<const std::string&>();
    const bool printable = std::all_of(s.begin(), s.end(), [](unsigned char c) { return c > ' ' && c < 0x7f; });
    if (s.empty() || s.size() > 64 || !printable)
        return invalidArgument("'" + s + "' is not a GPIO chip name (1-64 printable characters, no spaces)");
    if (s.front() == '/' && s.rfind("/dev/", 0) != 0) return invalidArgument("'" + s + "' is not under /dev/");
    return value;
}

Expected<json> checkBindAddress(const json& value) {
    const auto& s = value.get_ref<const std::string&>();
    unsigned char buffer[16];
    if (inet_pton(AF_INET, s.c_str(), buffer) == 1 || inet_pton(AF_INET6, s.c_str(), buffer) == 1) return value;
    return invalidArgument("'" + s + "' is not an IP address");
}

// "name[,name...]": DNS names (letters, digits, '-', '.'), at most 16 of 253 characters each.
Expected<json> checkHostNames(const json& value) {
    const auto& s = value.get_ref<const std::string&>();
    if (s.size() > 1024) return invalidArgument("at most 1024 characters");
    std::size_t names = 0;
    std::size_t start = 0;
    while (start <= s.size()) {
        const auto end = std::min(s.find(',', start), s.size());
        const std::string_view name(s.data() + start, end - start);
        if (!name.empty()) {
            names += 1;
            const bool ok = name.size() <= 253 && std::all_of(name.begin(), name.end(), [](char c) {
                                return std::isalnum(static_cast<unsigned char>(c)) || c == '-' || c == '.';
                            });
            if (!ok) return invalidArgument("'" + std::string(name.substr(0, 64)) + "' is not a DNS name");
        }
        start = end + 1;
    }
    if (names > 16) return invalidArgument("at most 16 names");
    return value;
}

// A TLS file of the plant's: empty (the self-signed pair), or an absolute path (the service's
// working folder is no place a plant would look for it).
Expected<json> checkTlsFile(const json& value) {
    const auto& s = value.get_ref<const std::string&>();
    if (!s.empty() && s.front() != '/') return invalidArgument("'" + s.substr(0, 64) + "' is not an absolute path");
    return value;
}

// The MQTT topic of the fleet's registry (server/fleet/fleet_registry.hpp): empty (the reader's
// own registry), or a topic name a broker delivers one retained document on: no wildcard (a
// filter with + or # would mix several lists), not one of the broker's own $ topics.
Expected<json> checkRegistryTopic(const json& value) {
    const auto& s = value.get_ref<const std::string&>();
    if (s.empty()) return value;
    if (s.find_first_of("+#") != std::string::npos)
        return invalidArgument("'" + s.substr(0, 64) + "' holds a wildcard (+ or #): name one topic");
    if (s.front() == '$') return invalidArgument("'" + s.substr(0, 64) + "' is one of the broker's own ($) topics");
    return value;
}

// A bearer token (RFC 6750 b64token): 16 to 128 of A-Z a-z 0-9 - . _ ~ + /, then any '='; or empty.
Expected<json> checkMetricsToken(const json& value) {
    const auto& s = value.get_ref<const std::string&>();
    if (s.empty()) return value;
    const auto end = s.find_last_not_of('=');
    const bool chars = end != std::string::npos &&
                       std::all_of(s.begin(), s.begin() + static_cast<std::ptrdiff_t>(end) + 1, [](char c) {
                           return std::isalnum(static_cast<unsigned char>(c)) != 0 || c == '-' || c == '.' ||
                                  c == '_' || c == '~' || c == '+' || c == '/';
                       });
    if (s.size() < 16 || s.size() > 128 || !chars)
        return invalidArgument("a token is 16 to 128 letters, digits and - . _ ~ + / (then any =), or empty");
    return value;
}

// The MQTT broker (server/fleet/mqtt_names.hpp): empty (MQTT off), or mqtt[s]://host[:port].
Expected<json> checkMqttBroker(const json& value) {
    const auto& s = value.get_ref<const std::string&>();
    if (s.empty()) return value;
    if (auto url = fleet::parseBrokerUrl(s); !url) return url.error();
    return value;
}

Expected<json> checkMqttClientId(const json& value) {
    const auto& s = value.get_ref<const std::string&>();
    if (s.empty()) return value;
    if (auto ok = fleet::checkClientId(s); !ok) return ok.error();
    return value;
}

// A Sparkplug id (group, node): none of + / # or spaces; the node id may be empty (the host name).
Expected<json> checkMqttGroupId(const json& value) {
    if (auto ok = fleet::checkSparkplugId(value.get_ref<const std::string&>(), "the group id"); !ok) return ok.error();
    return value;
}

Expected<json> checkMqttNodeId(const json& value) {
    const auto& s = value.get_ref<const std::string&>();
    if (s.empty()) return value;
    if (auto ok = fleet::checkSparkplugId(s, "the node id"); !ok) return ok.error();
    return value;
}

Expected<json> checkDockingGeometry(const json& value) {
    auto geometry = pose::dockingGeometryFromJson(value);
    if (!geometry) return geometry.error();
    return pose::toJson(*geometry); // normalised: every field present
}

// What every spec has: its key (from its typed constant), label and when a change applies.
template <typename T>
SettingSpec spec(SettingKey<T> key, std::string label, SettingApply apply, SettingType type) {
    SettingSpec s;
    s.key = std::string(key.name);
    s.label = std::move(label);
    s.apply = apply;
    s.type = type;
    return s;
}

SettingSpec intSetting(SettingKey<std::int64_t> key, std::string label, SettingApply apply, std::int64_t def,
                       double min, double max, std::string unit, std::string description) {
    SettingSpec s = spec(key, std::move(label), apply, SettingType::Int);
    s.default_value = def;
    s.min = min;
    s.max = max;
    s.unit = std::move(unit);
    s.description = std::move(description);
    return s;
}

SettingSpec doubleSetting(SettingKey<double> key, std::string label, SettingApply apply, double def, double min,
                          double max, std::string unit, std::string description) {
    SettingSpec s = spec(key, std::move(label), apply, SettingType::Double);
    s.default_value = def;
    s.min = min;
    s.max = max;
    s.unit = std::move(unit);
    s.description = std::move(description);
    return s;
}

SettingSpec enumSetting(SettingKey<std::string> key, std::string label, SettingApply apply, std::string def,
                        std::vector<std::string> allowed, std::string description) {
    SettingSpec s = spec(key, std::move(label), apply, SettingType::Enum);
    s.default_value = std::move(def);
    s.allowed = std::move(allowed);
    s.description = std::move(description);
    return s;
}

SettingSpec boolSetting(SettingKey<bool> key, std::string label, SettingApply apply, bool def,
                        std::string description) {
    SettingSpec s = spec(key, std::move(label), apply, SettingType::Bool);
    s.default_value = def;
    s.description = std::move(description);
    return s;
}

SettingSpec stringSetting(SettingKey<std::string> key, std::string label, SettingApply apply, std::string def,
                          Expected<json> (*check)(const json&), std::string rule, std::string description) {
    SettingSpec s = spec(key, std::move(label), apply, SettingType::String);
    s.default_value = std::move(def);
    s.check = check;
    s.rule = std::move(rule);
    s.description = std::move(description);
    return s;
}

std::vector<SettingSpec> makeSpecs() {
    const char* kIp = "an IPv4 or IPv6 address (0.0.0.0 or :: for every interface)";
    std::vector<SettingSpec> v;
    v.push_back(stringSetting(setting::kCameraDevice, "Cameras", SettingApply::Restart, "sim", checkCameraDevice,
                              "sim, replay:<folder or file>, or a V4L2 device /dev/...; several as "
                              "[NAME=]SPEC;[NAME=]SPEC (at most 4)",
                              "frame sources, numbered 1.. in this order: the simulated IR camera, replayed images, "
                              "or V4L2 cameras"));
    v.back().max_length = 4 * (32 + 1 + 255) + 3; // four named cameras of the longest SPEC
    v.push_back(intSetting(setting::kCameraWidth, "Image width", SettingApply::Live, 1280, 160, 4096, "px",
                           "capture width; applied live (the camera restarts streaming; a size it cannot take is "
                           "refused and the old one kept)"));
    v.push_back(intSetting(setting::kCameraHeight, "Image height", SettingApply::Live, 720, 120, 3072, "px",
                           "capture height; applied live, as camera.width"));
    v.push_back(intSetting(setting::kCameraFps, "Frame rate", SettingApply::Live, 60, 1, 240, "1/s",
                           "frame rate asked of the camera; applied live, as camera.width"));
    v.push_back(intSetting(setting::kCameraExposureUs, "Exposure time", SettingApply::Live, 2000, 10, 100000, "us",
                           "exposure time: kept in manual mode, the starting point of the automatic loop"));
    v.push_back(enumSetting(setting::kCameraExposureMode, "Exposure mode", SettingApply::Live, "auto",
                            {"auto", "manual"},
                            "auto: the exposure loop sets exposure and fill-light brightness from each frame; "
                            "manual: camera.exposure_us and light.brightness_percent are kept as set"));
    v.push_back(doubleSetting(setting::kCameraGainDb, "Gain", SettingApply::Live, 0, 0, 48, "dB",
                              "analogue gain (signal and noise alike); V4L2: dB above the gain control's minimum"));
    v.push_back(enumSetting(setting::kLightMode, "Fill light", SettingApply::Live, "strobe", {"off", "on", "strobe"},
                            "940 nm fill light: off, always on, or strobed with each exposure"));
    v.push_back(intSetting(setting::kLightBrightnessPercent, "Fill-light brightness", SettingApply::Live, 80, 0, 100,
                           "%", "fill-light brightness (PWM duty)"));
    v.push_back(intSetting(setting::kLightStrobeUs, "Strobe pulse", SettingApply::Live, 2000, 10, 100000, "us",
                           "strobe pulse length"));
    v.push_back(enumSetting(setting::kLightDriver, "Fill-light driver", SettingApply::Restart, "auto",
                            {"auto", "none", "simulated", "gpio", "pwm"},
                            "how the fill light is driven (at the next start): auto = the simulated light with the "
                            "simulated camera, none otherwise; gpio = one GPIO line (on/off, strobe); pwm = a sysfs "
                            "PWM channel (brightness)"));
    v.push_back(stringSetting(setting::kLightGpioChip, "GPIO chip", SettingApply::Restart, "gpiochip0", checkGpioChip,
                              "gpiochipN, /dev/gpiochipN, a chip number or label",
                              "GPIO chip of the light's line (light.driver gpio; at the next start)"));
    v.push_back(intSetting(setting::kLightGpioLine, "GPIO line", SettingApply::Restart, 0, 0, 1023, "",
                           "offset of the light's line on light.gpio_chip (light.driver gpio; at the next start)"));
    v.push_back(boolSetting(setting::kLightGpioActiveLow, "GPIO active low", SettingApply::Restart, false,
                            "the LED driver lights on a low level (light.driver gpio; at the next start)"));
    v.push_back(intSetting(setting::kLightPwmChip, "PWM chip", SettingApply::Restart, 0, 0, 63, "",
                           "PWM chip N of /sys/class/pwm/pwmchipN (light.driver pwm; at the next start)"));
    v.push_back(intSetting(setting::kLightPwmChannel, "PWM channel", SettingApply::Restart, 0, 0, 63, "",
                           "channel of light.pwm_chip (light.driver pwm; at the next start)"));
    v.push_back(enumSetting(setting::kDetectorMode, "What to read", SettingApply::Restart, "dah",
                            {"dah", "aruco", "dm", "dmbox"},
                            "what the detector reads: DAH patterns, single ArUco markers, bare or boxed Data Matrix"));
    v.push_back(intSetting(setting::kDetectorIdCount, "ID count K", SettingApply::Restart, marker::kDefaultIdCount, 2,
                           marker::kTag36h10Size, "", "id count K of the DAH id mapping (docs/dah-pattern.md)"));
    v.push_back(intSetting(setting::kDetectorMaxHamming, "ArUco bit corrections", SettingApply::Restart, 4, 0, 4,
                           "bits", "ArUco bits corrected at most; each extra bit makes false ids ~10x likelier"));
    v.push_back(doubleSetting(setting::kDetectorMinMarkerSidePx, "Smallest sub-marker", SettingApply::Restart, 24, 4,
                              1000, "px",
                              "smallest sub-marker side searched for; smaller finds farther markers, slower"));
    v.push_back(boolSetting(setting::kDetectorIdentifyByArucoPair, "Identify by ArUco pair", SettingApply::Restart,
                            true,
                            "when no Data Matrix decodes, two ArUco ids that map to exactly one registered payload "
                            "identify the station (flagged as such)"));
    v.push_back(boolSetting(setting::kDetectorTrackedReads, "Tracked reads", SettingApply::Restart, true,
                            "once a pattern is read, frames that show only some of its sub-markers where its last "
                            "pose predicts them continue it (flagged as tracked)"));
    v.push_back(intSetting(setting::kDetectorTrackMaxFrames, "Longest track", SettingApply::Restart, 120, 1, 3600,
                           "frames",
                           "longest a pattern is continued by tracking without a read of its own Data Matrix or ids"));
    v.push_back(doubleSetting(setting::kPatternSizeMm, "Pattern size", SettingApply::Restart, 50, 5, 2000, "mm",
                              "printed side of the DAH pattern, for pose"));
    // The validity rule (core/pose/pose.hpp ValidityRule, docs/pose.md "When a pose is valid"):
    // applied live, from the next frame.
    const pose::ValidityRule rule;
    v.push_back(doubleSetting(setting::kPoseMaxPositionSdMm, "Position uncertainty, at most", SettingApply::Live,
                              rule.max_position_sd_mm, 0.01, 100, "mm",
                              "a pose is valid only when the standard deviation of the pattern's position along "
                              "every camera axis is at most this"));
    v.push_back(doubleSetting(setting::kPoseMaxRotationSdDeg, "Rotation uncertainty, at most", SettingApply::Live,
                              rule.max_rotation_sd_deg, 0.01, 90, "degrees",
                              "... and that of its rotation about every camera axis"));
    v.push_back(doubleSetting(setting::kPoseMaxRmsPx, "Reprojection error, at most", SettingApply::Live,
                              rule.max_rms_px, 0.05, 50, "px", "... and the RMS reprojection error of its corners"));
    v.push_back(intSetting(setting::kPoseMinCorners, "Corners, at least", SettingApply::Live, rule.min_points, 4, 16,
                           "corners", "... and it uses at least this many corners (4 per sub-marker found)"));
    v.push_back(doubleSetting(setting::kPoseMinSpread, "Corner spread, at least", SettingApply::Live, rule.min_spread,
                              0, 1, "",
                              "... spanning at least this share of the pattern (square root of their hull's area "
                              "over the side: two diagonal ArUco cells 0.8, one cell 0.45)"));
    v.push_back(doubleSetting(setting::kPoseMaxAmbiguityDeg, "Ambiguity, at most", SettingApply::Live,
                              rule.max_ambiguity_deg, 0.1, 180, "degrees",
                              "... and, where both planar solutions fit alike, they lie at most this far apart"));
    const pose::DockingLimits docking;
    v.push_back(doubleSetting(setting::kDockingMaxXSdMm, "Docking x uncertainty, at most", SettingApply::Live,
                              docking.max_x_sd_mm, 0.01, 1000, "mm",
                              "the docking output is valid only when the standard deviation of its x is at most "
                              "this (and the pose is valid)"));
    v.push_back(doubleSetting(setting::kDockingMaxYSdMm, "Docking y uncertainty, at most", SettingApply::Live,
                              docking.max_y_sd_mm, 0.01, 1000, "mm", "... and that of its y"));
    v.push_back(doubleSetting(setting::kDockingMaxThetaSdDeg, "Docking heading uncertainty, at most",
                              SettingApply::Live, docking.max_theta_sd_deg, 0.01, 90, "degrees",
                              "... and that of its theta"));
    {
        SettingSpec s = spec(setting::kDockingGeometry, "Docking geometry", SettingApply::Live, SettingType::Json);
        s.default_value = pose::toJson(pose::DockingGeometry{});
        s.check = checkDockingGeometry;
        s.rule = "a docking geometry object (docs/pose.md): finite numbers, |angles| <= 180, positions within 100 m";
        s.description = "camera mounting on the robot and the docking target relative to the pattern; applied live";
        v.push_back(std::move(s));
    }
    v.push_back(stringSetting(setting::kWebBind, "Web address", SettingApply::Restart, "127.0.0.1", checkBindAddress,
                              kIp, "address of the web UI and HTTP API"));
    v.push_back(intSetting(setting::kWebPort, "Web port", SettingApply::Restart, 8080, 1, 65535, "",
                           "TCP port of the web UI and HTTP API"));
    v.push_back(stringSetting(setting::kWebHostNames, "Web host names", SettingApply::Restart, "", checkHostNames,
                              "DNS names, comma-separated (at most 16)",
                              "names browsers may reach the web UI by, besides its address and this machine's "
                              "host name (a TLS proxy's name, the plant DNS's); any other Host is refused"));
    v.push_back(intSetting(setting::kWebStreamFps, "Live view frame rate", SettingApply::Live, 10, 1, 30, "1/s",
                           "live view frames per second sent to each browser (apart from the camera's rate)"));
    v.push_back(intSetting(setting::kWebStreamWidth, "Live view width", SettingApply::Live, 640, 160, 1920, "px",
                           "live view image width (height in proportion; frames are never enlarged)"));
    v.push_back(intSetting(setting::kWebJpegQuality, "Live view JPEG quality", SettingApply::Live, 75, 10, 95, "",
                           "live view JPEG quality"));
    v.push_back(boolSetting(setting::kWebHttps, "HTTPS", SettingApply::Restart, false,
                            "serve the web UI over TLS only (plain HTTP on the port is redirected; browsers are told "
                            "to keep to HTTPS for a year)"));
    v.push_back(stringSetting(setting::kWebTlsCertificate, "TLS certificate", SettingApply::Restart, "", checkTlsFile,
                              "empty, or an absolute path",
                              "PEM certificate (chain) of the web port; empty: the "
                              "self-signed one made beside the store (tls/cert.pem)"));
    v.push_back(stringSetting(setting::kWebTlsKey, "TLS key", SettingApply::Restart, "", checkTlsFile,
                              "empty, or an absolute path",
                              "PEM private key of web.tls_certificate (unencrypted, "
                              "readable by the service only); empty: the self-signed pair's (tls/key.pem)"));
    v.push_back(boolSetting(setting::kMetricsEnabled, "Prometheus metrics", SettingApply::Live, true,
                            "serve GET /metrics on the web port (Prometheus text format; off: 404)"));
    v.push_back(stringSetting(setting::kMetricsToken, "Metrics token", SettingApply::Live, "", checkMetricsToken,
                              "empty, or 16 to 128 letters, digits and - . _ ~ + / (then any =)",
                              "the bearer token a scrape of /metrics must send (Authorization: Bearer ...); "
                              "empty: none asked; the web UI never shows it, only whether it is set"));
    v.back().secret = true;
    v.push_back(stringSetting(setting::kModbusBind, "Modbus address", SettingApply::Restart, "127.0.0.1",
                              checkBindAddress, kIp, "address of the Modbus TCP server"));
    v.push_back(intSetting(setting::kModbusPort, "Modbus port", SettingApply::Restart, 1502, 1, 65535, "",
                           "TCP port of the Modbus TCP server"));
    v.push_back(stringSetting(setting::kStreamBind, "Stream address", SettingApply::Restart, "127.0.0.1",
                              checkBindAddress, kIp, "address of the binary result stream"));
    v.push_back(intSetting(setting::kStreamPort, "Stream port", SettingApply::Restart, 5020, 1, 65535, "",
                           "TCP port of the binary result stream"));
    v.push_back(enumSetting(setting::kLogLevel, "Event log level", SettingApply::Live, "info",
                            {"debug", "info", "warning", "error"}, "least level of the events kept in the event log"));
    v.push_back(intSetting(setting::kLogRetentionDays, "Event log retention", SettingApply::Live, 30, 1, 3650, "days",
                           "events older than this are deleted (a change applies at the next hourly pruning)"));
    v.push_back(intSetting(setting::kLogMaxRows, "Event log size", SettingApply::Live, 100000, 1000, 10000000, "rows",
                           "the oldest events beyond this are deleted"));
    v.push_back(intSetting(setting::kCountersFlushIntervalS, "Counter write interval", SettingApply::Restart, 10, 1,
                           3600, "s",
                           "how often the counters are written to the store (a crash loses at most this much)"));
    v.push_back(intSetting(setting::kRecordingsMaxMb, "Recordings space", SettingApply::Restart, 512, 10, 1048576, "MB",
                           "space the recordings (fima serve --record-dir) may take together; the oldest go first "
                           "(at the next start)"));
    v.push_back(intSetting(setting::kRecordingsKeepFreeMb, "Free space kept", SettingApply::Restart, 256, 0, 1048576,
                           "MB",
                           "free space a recording must leave on its disk, for the store; the oldest go first, and "
                           "one that cannot fit is not saved (at the next start)"));
    v.push_back(intSetting(setting::kRecordingsNoReadFrames, "No-read images kept", SettingApply::Live, 20, 0, 100,
                           "frames",
                           "last frames of each camera that gave no read or no valid pose, kept to be seen on the "
                           "No-reads page (and in --record-dir's no-reads folder); 0: none"));
    v.push_back(intSetting(setting::kRecordingsNoReadIntervalMs, "No-read image interval", SettingApply::Live, 1000, 0,
                           3600000, "ms",
                           "of a run of failures with the same reason, the first frame is kept, then at most one "
                           "per this interval; 0: every frame"));
    // MQTT to the plant's broker (docs/fleet.md "MQTT (Sparkplug B and JSON)"): all at the next start.
    v.push_back(stringSetting(setting::kMqttBroker, "MQTT broker", SettingApply::Restart, "", checkMqttBroker,
                              "empty, or mqtt://host[:port] or mqtts://host[:port]",
                              "the plant's MQTT broker the reader publishes its results and health to; empty: MQTT "
                              "off (fima serve --mqtt URL sets it for one run)"));
    v.push_back(enumSetting(setting::kMqttMode, "MQTT payloads", SettingApply::Restart, "sparkplug",
                            {"sparkplug", "json"},
                            "sparkplug: Eclipse Sparkplug B 3.0 (births, deaths, aliases; Ignition and other SCADA "
                            "read it); json: plain JSON under fima/<node>/"));
    v.push_back(stringSetting(setting::kMqttClientId, "MQTT client id", SettingApply::Restart, "", checkMqttClientId,
                              "empty, or 1-64 printable ASCII characters without spaces",
                              "the MQTT client id, unique on the broker; empty: fima-<node id>"));
    v.push_back(stringSetting(setting::kMqttUsername, "MQTT user name", SettingApply::Restart, "", nullptr, "",
                              "the user name given to the broker; empty: none"));
    v.push_back(stringSetting(setting::kMqttPasswordFile, "MQTT password file", SettingApply::Restart, "", checkTlsFile,
                              "empty, or an absolute path",
                              "a file (readable by the service only) holding the broker password on one line; the "
                              "password itself is never stored here"));
    v.push_back(stringSetting(setting::kMqttTlsCaFile, "MQTT CA file", SettingApply::Restart, "", checkTlsFile,
                              "empty, or an absolute path",
                              "mqtts://: the PEM CA certificate(s) the broker's certificate must chain to; empty: "
                              "the system's CA certificates"));
    v.push_back(stringSetting(setting::kMqttGroupId, "Sparkplug group id", SettingApply::Restart, "FiMa",
                              checkMqttGroupId, "1-64 bytes, no spaces, none of + / #",
                              "the Sparkplug group the reader belongs to (spBv1.0/<group>/...)"));
    v.push_back(stringSetting(setting::kMqttNodeId, "Sparkplug node id", SettingApply::Restart, "", checkMqttNodeId,
                              "empty, or 1-64 bytes, no spaces, none of + / #",
                              "the reader's edge node id (and its JSON topics' fima/<node>/); empty: the host name, "
                              "those characters replaced by _"));
    v.push_back(doubleSetting(setting::kMqttMaxRateHz, "MQTT rate per camera", SettingApply::Restart, 10, 0.1, 60,
                              "1/s",
                              "a camera's results go out when they change, at most this often (its counters every "
                              "5 s): 40 readers at 60 fps then send 400 messages a second, not 2400"));
    v.push_back(intSetting(setting::kMqttKeepaliveS, "MQTT keepalive", SettingApply::Restart, 30, 5, 600, "s",
                           "MQTT keepalive: the broker sends the reader's last will (NDEATH) about 1.5 times this "
                           "after the reader falls silent"));
    v.push_back(stringSetting(setting::kFleetRegistryTopic, "Fleet registry topic", SettingApply::Restart, "",
                              checkRegistryTopic,
                              "empty, or an MQTT topic without wildcards (+, #) nor a leading $, at most 200 bytes",
                              "the MQTT topic whose retained document is the marker registry (docs/fleet.md); empty: "
                              "the reader's own registry. While set, the registry is the fleet's: editing it here is "
                              "refused (subscribed at the next start)"));
    v.back().max_length = 200;
    for (SettingSpec& spec : v) {
        const std::string_view key = spec.key;
        spec.per_camera = (key.starts_with("camera.") && key != setting::kCameraDevice.name) ||
                          key.starts_with("light.") || key == setting::kDockingGeometry.name;
    }
    return v;
}

const std::vector<SettingSpec>& specs() {
    static const std::vector<SettingSpec> kSpecs = makeSpecs();
    return kSpecs;
}

std::string number(double v) {
    if (v == std::floor(v) && std::abs(v) < 1e15) return std::to_string(static_cast<std::int64_t>(v));
    json j = v;
    return j.dump();
}

std::string shown(const json& value) {
    std::string s = value.dump();
    if (s.size() > 60) s = s.substr(0, 57) + "...";
    return s;
}

} // namespace

const char* settingApplyName(SettingApply apply) { return apply == SettingApply::Live ? "live" : "restart"; }

std::string_view settingGroup(std::string_view key) { return key.substr(0, key.find('.')); }

std::string_view settingGroupLabel(std::string_view group) {
    static constexpr std::array<std::pair<std::string_view, std::string_view>, 15> kGroups{{
        {"camera", "Camera"},
        {"light", "Fill light"},
        {"detector", "Detector"},
        {"pattern", "Pattern"},
        {"pose", "Pose validity"},
        {"docking", "Docking"},
        {"web", "Web UI"},
        {"metrics", "Metrics"},
        {"modbus", "Modbus TCP"},
        {"stream", "Result stream"},
        {"log", "Event log"},
        {"counters", "Counters"},
        {"recordings", "Recordings"},
        {"mqtt", "MQTT"},
        {"fleet", "Fleet"},
    }};
    for (const auto& [name, label] : kGroups)
        if (name == group) return label;
    return group;
}

const char* settingTypeName(SettingType type) {
    switch (type) {
    case SettingType::Int:
        return "int";
    case SettingType::Double:
        return "double";
    case SettingType::Bool:
        return "bool";
    case SettingType::String:
        return "string";
    case SettingType::Enum:
        return "enum";
    case SettingType::Json:
        return "json";
    }
    return "?";
}

std::span<const SettingSpec> settingSpecs() { return specs(); }

const SettingSpec* findSetting(std::string_view key) {
    for (const auto& s : specs()) {
        if (s.key == key) return &s;
    }
    return nullptr;
}

std::string describeRule(const SettingSpec& spec) {
    switch (spec.type) {
    case SettingType::Int:
        return "an integer from " + number(spec.min) + " to " + number(spec.max);
    case SettingType::Double:
        return "a number from " + number(spec.min) + " to " + number(spec.max);
    case SettingType::Bool:
        return "true or false";
    case SettingType::String:
        return spec.rule.empty() ? "a string of at most " + std::to_string(spec.max_length) + " bytes" : spec.rule;
    case SettingType::Enum: {
        std::string s = "one of";
        for (std::size_t i = 0; i < spec.allowed.size(); ++i)
            s += (i == 0 ? " " : ", ") + spec.allowed[i];
        return s;
    }
    case SettingType::Json:
        return spec.rule;
    }
    return {};
}

Expected<json> validateSetting(const SettingSpec& spec, const json& value) {
    auto refuse = [&](const std::string& why) -> Error {
        return invalidArgument(spec.key + ": " + shown(value) + " is not allowed" +
                               (why.empty() ? "" : " (" + why + ")") + ": " + describeRule(spec));
    };
    switch (spec.type) {
    case SettingType::Int: {
        if (!value.is_number_integer()) return refuse("not an integer");
        // Compare as integers: a huge unsigned value must not wrap into range.
        if (value.is_number_unsigned() && value.get<std::uint64_t>() > static_cast<std::uint64_t>(spec.max)) {
            return refuse("out of range");
        }
        const auto v = value.get<std::int64_t>();
        if (static_cast<double>(v) < spec.min || static_cast<double>(v) > spec.max) return refuse("out of range");
        return json(v);
    }
    case SettingType::Double: {
        if (!value.is_number()) return refuse("not a number");
        const auto v = value.get<double>();
        if (!std::isfinite(v)) return refuse("not finite");
        if (v < spec.min || v > spec.max) return refuse("out of range");
        return json(v);
    }
    case SettingType::Bool:
        if (!value.is_boolean()) return refuse("not true or false");
        return value;
    case SettingType::String: {
        if (!value.is_string()) return refuse("not a string");
        const auto& s = value.get_ref<const std::string&>();
        if (auto problem = store_detail::textProblem(s, spec.max_length)) return refuse(*problem);
        if (spec.check != nullptr) {
            auto checked = spec.check(value);
            if (!checked) return refuse(checked.error().message);
            return checked;
        }
        return value;
    }
    case SettingType::Enum:
        if (!value.is_string()) return refuse("not a string");
        if (std::find(spec.allowed.begin(), spec.allowed.end(), value.get<std::string>()) == spec.allowed.end()) {
            return refuse("");
        }
        return value;
    case SettingType::Json: {
        auto checked = spec.check(value);
        if (!checked) return invalidArgument(spec.key + ": " + checked.error().message + "; expected " + spec.rule);
        return checked;
    }
    }
    return refuse("unknown type");
}

Expected<json> validateSetting(std::string_view key, const json& value) {
    const SettingSpec* spec = findSetting(key);
    if (spec == nullptr)
        return invalidArgument("unknown setting '" + std::string(key) + "' (docs/store.md lists them)");
    return validateSetting(*spec, value);
}

Status validateSettings(const SettingMap& effective) {
    std::map<std::int64_t, std::string> ports;
    for (const auto& key : {setting::kWebPort.name, setting::kModbusPort.name, setting::kStreamPort.name}) {
        const auto it = effective.find(key);
        if (it == effective.end() || !it->second.is_number_integer()) continue;
        const auto port = it->second.get<std::int64_t>();
        const auto [other, fresh] = ports.emplace(port, std::string(key));
        if (!fresh) {
            return invalidArgument(std::string(key) + " and " + other->second + " are both " + std::to_string(port) +
                                   ": the web, Modbus and stream listeners need different ports");
        }
    }
    return Done{};
}

SettingMap defaultSettings() {
    SettingMap m;
    for (const auto& s : specs())
        m.emplace(s.key, s.default_value);
    return m;
}

} // namespace fima::server
