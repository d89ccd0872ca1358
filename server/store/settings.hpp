// The reader's settings: a fixed registry of typed keys, each with its default, its rule (range
// or allowed values) and what it means. Values travel as JSON (the web UI's and the store's
// form); every value from outside passes validateSetting before it is stored, and a set of
// values passes validateSettings (rules across keys) before it is committed. docs/store.md
// lists every key.
// Thread-safety: the registry is immutable after static initialisation; every function is
// reentrant.
#pragma once

#include <cstdint>
#include <map>
#include <optional>
#include <span>
#include <string>
#include <string_view>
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

using SettingMap = std::map<std::string, nlohmann::json, std::less<>>;

// NOLINTNEXTLINE(bugprone-exception-escape): json's destructor may allocate; bad_alloc there ends the process
struct SettingSpec {
    std::string key;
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

} // namespace fima::server
