// The reader's settings: the one schema. Each key is declared once, here, as a typed constant
// (setting::kCameraWidth is a SettingKey<std::int64_t>), and its spec once, in settings.cpp: its
// label, when a change takes effect, its default, its rule (range or allowed values) and what it
// means. Code reads a setting through its constant (Store::get, findValue), never by a string or
// with a default of its own; the web UI's labels and `fima config`'s list come from the specs.
// Values travel as JSON (the web UI's and the store's form); every value from outside passes
// validateSetting before it is stored, and a set of values passes validateSettings (rules across
// keys) before it is committed. docs/store.md lists every key.
// Thread-safety: the registry is immutable after static initialisation; every function is
// reentrant.
#pragma once

#include <cassert>
#include <cstdint>
#include <map>
#include <optional>
#include <span>
#include <string>
#include <string_view>
#include <tuple>
#include <vector>

#include <nlohmann/json.hpp>

#include "core/common/expected.hpp"

namespace fima::server {

enum class SettingType {
    Int,    // a JSON integer within [min, max]
    Double, // a finite JSON number within [min, max]
    Bool,   // true or false
    String, // a UTF-8 string without control characters, at most max_length bytes
    Enum,   // one of `allowed`
    Json,   // a JSON value checked (and normalised) by `check`
};
[[nodiscard]] const char* settingTypeName(SettingType type);

// When a stored change takes effect: at once, from the next frame or request (the service applies
// it while it runs), or at the next start of the service.
enum class SettingApply : std::uint8_t { Live, Restart };
[[nodiscard]] const char* settingApplyName(SettingApply apply); // "live", "restart"

// A setting's key with the C++ type of its value: std::int64_t (Int), double (Double), bool
// (Bool), std::string (String, Enum) or nlohmann::json (Json). settings.cpp's table takes the
// constants below, so that a key's type and its spec's type cannot differ.
template <typename T>
struct SettingKey {
    std::string_view name;
};

// Every setting's key, grouped as the UI shows them.
namespace setting {
inline constexpr SettingKey<std::string> kCameraDevice{"camera.device"};
inline constexpr SettingKey<std::int64_t> kCameraWidth{"camera.width"};
inline constexpr SettingKey<std::int64_t> kCameraHeight{"camera.height"};
inline constexpr SettingKey<std::int64_t> kCameraFps{"camera.fps"};
inline constexpr SettingKey<std::int64_t> kCameraExposureUs{"camera.exposure_us"};
inline constexpr SettingKey<std::string> kCameraExposureMode{"camera.exposure_mode"};
inline constexpr SettingKey<double> kCameraGainDb{"camera.gain_db"};

inline constexpr SettingKey<std::string> kLightMode{"light.mode"};
inline constexpr SettingKey<std::int64_t> kLightBrightnessPercent{"light.brightness_percent"};
inline constexpr SettingKey<std::int64_t> kLightStrobeUs{"light.strobe_us"};
inline constexpr SettingKey<std::string> kLightDriver{"light.driver"};
inline constexpr SettingKey<std::string> kLightGpioChip{"light.gpio_chip"};
inline constexpr SettingKey<std::int64_t> kLightGpioLine{"light.gpio_line"};
inline constexpr SettingKey<bool> kLightGpioActiveLow{"light.gpio_active_low"};
inline constexpr SettingKey<std::int64_t> kLightPwmChip{"light.pwm_chip"};
inline constexpr SettingKey<std::int64_t> kLightPwmChannel{"light.pwm_channel"};

inline constexpr SettingKey<std::string> kDetectorMode{"detector.mode"};
inline constexpr SettingKey<std::int64_t> kDetectorIdCount{"detector.id_count"};
inline constexpr SettingKey<std::int64_t> kDetectorMaxHamming{"detector.max_hamming"};
inline constexpr SettingKey<double> kDetectorMinMarkerSidePx{"detector.min_marker_side_px"};
inline constexpr SettingKey<bool> kDetectorIdentifyByArucoPair{"detector.identify_by_aruco_pair"};
inline constexpr SettingKey<bool> kDetectorTrackedReads{"detector.tracked_reads"};
inline constexpr SettingKey<std::int64_t> kDetectorTrackMaxFrames{"detector.track_max_frames"};

inline constexpr SettingKey<double> kPatternSizeMm{"pattern.size_mm"};

inline constexpr SettingKey<double> kPoseMaxPositionSdMm{"pose.max_position_sd_mm"};
inline constexpr SettingKey<double> kPoseMaxRotationSdDeg{"pose.max_rotation_sd_deg"};
inline constexpr SettingKey<double> kPoseMaxRmsPx{"pose.max_rms_px"};
inline constexpr SettingKey<std::int64_t> kPoseMinCorners{"pose.min_corners"};
inline constexpr SettingKey<double> kPoseMinSpread{"pose.min_spread"};
inline constexpr SettingKey<double> kPoseMaxAmbiguityDeg{"pose.max_ambiguity_deg"};

inline constexpr SettingKey<double> kDockingMaxXSdMm{"docking.max_x_sd_mm"};
inline constexpr SettingKey<double> kDockingMaxYSdMm{"docking.max_y_sd_mm"};
inline constexpr SettingKey<double> kDockingMaxThetaSdDeg{"docking.max_theta_sd_deg"};
inline constexpr SettingKey<nlohmann::json> kDockingGeometry{"docking.geometry"};

inline constexpr SettingKey<std::string> kWebBind{"web.bind"};
inline constexpr SettingKey<std::int64_t> kWebPort{"web.port"};
inline constexpr SettingKey<std::string> kWebHostNames{"web.host_names"};
inline constexpr SettingKey<std::int64_t> kWebStreamFps{"web.stream_fps"};
inline constexpr SettingKey<std::int64_t> kWebStreamWidth{"web.stream_width"};
inline constexpr SettingKey<std::int64_t> kWebJpegQuality{"web.jpeg_quality"};
inline constexpr SettingKey<bool> kWebHttps{"web.https"};
inline constexpr SettingKey<std::string> kWebTlsCertificate{"web.tls_certificate"};
inline constexpr SettingKey<std::string> kWebTlsKey{"web.tls_key"};

inline constexpr SettingKey<bool> kMetricsEnabled{"metrics.enabled"};
inline constexpr SettingKey<std::string> kMetricsToken{"metrics.token"};

inline constexpr SettingKey<std::string> kModbusBind{"modbus.bind"};
inline constexpr SettingKey<std::int64_t> kModbusPort{"modbus.port"};

inline constexpr SettingKey<std::string> kStreamBind{"stream.bind"};
inline constexpr SettingKey<std::int64_t> kStreamPort{"stream.port"};

inline constexpr SettingKey<std::string> kLogLevel{"log.level"};
inline constexpr SettingKey<std::int64_t> kLogRetentionDays{"log.retention_days"};
inline constexpr SettingKey<std::int64_t> kLogMaxRows{"log.max_rows"};

inline constexpr SettingKey<std::int64_t> kCountersFlushIntervalS{"counters.flush_interval_s"};

inline constexpr SettingKey<std::int64_t> kRecordingsMaxMb{"recordings.max_mb"};
inline constexpr SettingKey<std::int64_t> kRecordingsKeepFreeMb{"recordings.keep_free_mb"};
inline constexpr SettingKey<std::int64_t> kRecordingsNoReadFrames{"recordings.no_read_frames"};
inline constexpr SettingKey<std::int64_t> kRecordingsNoReadIntervalMs{"recordings.no_read_interval_ms"};

inline constexpr SettingKey<std::string> kMqttBroker{"mqtt.broker"};
inline constexpr SettingKey<std::string> kMqttMode{"mqtt.mode"};
inline constexpr SettingKey<std::string> kMqttClientId{"mqtt.client_id"};
inline constexpr SettingKey<std::string> kMqttUsername{"mqtt.username"};
inline constexpr SettingKey<std::string> kMqttPasswordFile{"mqtt.password_file"};
inline constexpr SettingKey<std::string> kMqttTlsCaFile{"mqtt.tls_ca_file"};
inline constexpr SettingKey<std::string> kMqttGroupId{"mqtt.group_id"};
inline constexpr SettingKey<std::string> kMqttNodeId{"mqtt.node_id"};
inline constexpr SettingKey<double> kMqttMaxRateHz{"mqtt.max_rate_hz"};
inline constexpr SettingKey<std::int64_t> kMqttKeepaliveS{"mqtt.keepalive_s"};

inline constexpr SettingKey<std::string> kFleetRegistryTopic{"fleet.registry_topic"};

// All of them, for the tests that check each against its spec.
inline constexpr std::tuple kAll{kCameraDevice,
                                 kCameraWidth,
                                 kCameraHeight,
                                 kCameraFps,
                                 kCameraExposureUs,
                                 kCameraExposureMode,
                                 kCameraGainDb,
                                 kLightMode,
                                 kLightBrightnessPercent,
                                 kLightStrobeUs,
                                 kLightDriver,
                                 kLightGpioChip,
                                 kLightGpioLine,
                                 kLightGpioActiveLow,
                                 kLightPwmChip,
                                 kLightPwmChannel,
                                 kDetectorMode,
                                 kDetectorIdCount,
                                 kDetectorMaxHamming,
                                 kDetectorMinMarkerSidePx,
                                 kDetectorIdentifyByArucoPair,
                                 kDetectorTrackedReads,
                                 kDetectorTrackMaxFrames,
                                 kPatternSizeMm,
                                 kPoseMaxPositionSdMm,
                                 kPoseMaxRotationSdDeg,
                                 kPoseMaxRmsPx,
                                 kPoseMinCorners,
                                 kPoseMinSpread,
                                 kPoseMaxAmbiguityDeg,
                                 kDockingMaxXSdMm,
                                 kDockingMaxYSdMm,
                                 kDockingMaxThetaSdDeg,
                                 kDockingGeometry,
                                 kWebBind,
                                 kWebPort,
                                 kWebHostNames,
                                 kWebStreamFps,
                                 kWebStreamWidth,
                                 kWebJpegQuality,
                                 kWebHttps,
                                 kWebTlsCertificate,
                                 kWebTlsKey,
                                 kMetricsEnabled,
                                 kMetricsToken,
                                 kModbusBind,
                                 kModbusPort,
                                 kStreamBind,
                                 kStreamPort,
                                 kLogLevel,
                                 kLogRetentionDays,
                                 kLogMaxRows,
                                 kCountersFlushIntervalS,
                                 kRecordingsMaxMb,
                                 kRecordingsKeepFreeMb,
                                 kRecordingsNoReadFrames,
                                 kRecordingsNoReadIntervalMs,
                                 kMqttBroker,
                                 kMqttMode,
                                 kMqttClientId,
                                 kMqttUsername,
                                 kMqttPasswordFile,
                                 kMqttTlsCaFile,
                                 kMqttGroupId,
                                 kMqttNodeId,
                                 kMqttMaxRateHz,
                                 kMqttKeepaliveS,
                                 kFleetRegistryTopic};
} // namespace setting

using SettingMap = std::map<std::string, nlohmann::json, std::less<>>;

// NOLINTNEXTLINE(bugprone-exception-escape): json's destructor may allocate; bad_alloc there ends the process
struct SettingSpec {
    std::string key;
    std::string label; // what the UI shows: "Frame rate"
    SettingApply apply = SettingApply::Restart;
    SettingType type = SettingType::Int;
    nlohmann::json default_value;
    double min = 0; // Int, Double
    double max = 0;
    std::vector<std::string> allowed; // Enum
    std::size_t max_length = 255;     // String
    // String and Json: further checks; returns the value to store (normalised) or why not.
    // `rule` says in words what it accepts.
    Expected<nlohmann::json> (*check)(const nlohmann::json& value) = nullptr;
    std::string rule;
    std::string unit;
    std::string description;
    // Each camera has its own value (docs/store.md "Several cameras"): the camera.* keys but
    // camera.device, the light.* keys and docking.geometry. The others are the reader's.
    bool per_camera = false;
    // A credential (metrics.token): the web API never shows its value, only whether it is set
    // (docs/security.md); the store, `fima config` on the reader and backups hold it.
    bool secret = false;
};

// Every setting, in the order the UI and docs/store.md show them.
[[nodiscard]] std::span<const SettingSpec> settingSpecs();
// The spec of `key`, or null when there is no such setting.
[[nodiscard]] const SettingSpec* findSetting(std::string_view key);

// What `spec` accepts, in words: "an integer from 1 to 65535", "one of off, on, strobe".
[[nodiscard]] std::string describeRule(const SettingSpec& spec);

// `value` checked against `spec`; returns it as it will be stored (an Int given as 5.0 is not
// accepted: integers must be JSON integers). Errors (InvalidArgument) name the key and the rule:
// "camera.fps: 500 is not allowed: an integer from 1 to 240".
[[nodiscard]] Expected<nlohmann::json> validateSetting(const SettingSpec& spec, const nlohmann::json& value);
// The same for a key by name; an unknown key is an error naming it.
[[nodiscard]] Expected<nlohmann::json> validateSetting(std::string_view key, const nlohmann::json& value);

// Rules across keys, over the complete effective settings (every key, defaults filled in): the
// web, Modbus and stream listeners need three different ports.
[[nodiscard]] Status validateSettings(const SettingMap& effective);

// Every key with its default.
[[nodiscard]] SettingMap defaultSettings();

// The group of a key (its part before the dot: "camera") and the group's label ("Camera").
[[nodiscard]] std::string_view settingGroup(std::string_view key);
[[nodiscard]] std::string_view settingGroupLabel(std::string_view group);

// ---- typed access ----

// The spec of `key` (every constant has one: the tests check).
template <typename T>
[[nodiscard]] const SettingSpec& specOf(SettingKey<T> key) {
    const SettingSpec* spec = findSetting(key.name);
    assert(spec != nullptr);
    return *spec;
}

// `key`'s default.
template <typename T>
[[nodiscard]] T defaultOf(SettingKey<T> key) {
    return specOf(key).default_value.template get<T>();
}

// `key`'s value in `values` (a set of changes, or the effective settings): none when `values` does
// not hold it; the error of validateSetting when it holds a value the schema refuses.
template <typename T>
[[nodiscard]] Expected<std::optional<T>> findValue(const SettingMap& values, SettingKey<T> key) {
    const auto it = values.find(key.name);
    if (it == values.end()) return std::optional<T>{};
    auto checked = validateSetting(specOf(key), it->second);
    if (!checked) return checked.error();
    return std::optional<T>{checked->template get<T>()};
}

// `key`'s value in effective settings (every key there, each value passed its rule: what
// Store::settings() and defaultSettings() give), or its default where `effective` lacks it.
template <typename T>
[[nodiscard]] T valueIn(const SettingMap& effective, SettingKey<T> key) {
    const auto it = effective.find(key.name);
    return it != effective.end() ? it->second.template get<T>() : defaultOf(key);
}

// Whether `values` holds `key`.
template <typename T>
[[nodiscard]] bool holds(const SettingMap& values, SettingKey<T> key) {
    return values.find(key.name) != values.end();
}

} // namespace fima::server
