// libFuzzer target: arbitrary bytes as JSON from outside (parsed as the reader parses it, within
// core/common/bounded_json.hpp's limits): a settings update (PUT /api/settings, fima config set),
// a calibration (POST /api/calibrations) and a configuration to restore (POST
// /api/config/restore, fima config import), through the store's checks and writes.
// Each input starts from the same stored configuration (a baseline restored first), so a crash
// replays alone. Beyond the sanitizers' checks it aborts when
// - a value validateSetting accepts does not validate again to itself (the stored form is final);
// - Store::setSettings refuses a set and yet changed a setting, or accepts it and a setting
//   then reads back other than its validated value;
// - Store::importConfiguration refuses a document and yet changed what exportConfiguration
//   gives, or accepts it and the export does not import again to the same export;
// - an accepted calibration's JSON does not validate again after a dump and parse.
#include <cstddef>
#include <cstdint>
#include <cstdlib>
#include <filesystem>
#include <memory>
#include <string>
#include <string_view>
#include <utility>

#include <nlohmann/json.hpp>
#include <unistd.h>

#include "core/common/bounded_json.hpp"
#include "server/store/calibration_json.hpp"
#include "server/store/settings.hpp"
#include "server/store/store.hpp"

using nlohmann::json;
namespace fs = fima::server;

namespace {

void check(bool ok) {
    if (!ok) std::abort();
}

json baseline() {
    const json calibration = {{"format", "fima-calibration/1"},
                              {"image_size", {{"width", 1280}, {"height", 720}}},
                              {"camera_matrix", {{1000, 0, 640}, {0, 1000, 360}, {0, 0, 1}}},
                              {"distortion", {-0.1, 0.05, 0, 0, 0}},
                              {"rms_px", 0.21}};
    return {{"format", "fima-config/1"},
            {"settings", {{"camera.fps", 30}, {"modbus.port", 1503}}},
            {"calibrations", {{{"name", "bench"}, {"active", true}, {"created_ms", 1}, {"calibration", calibration}}}},
            {"markers", {{{"payload", "DOCK-1"}, {"name", "dock one"}, {"note", ""}, {"created_ms", 2}}}}};
}

// The export without its time stamp (which changes from one export to the next).
json exported(const fs::Store& store) {
    auto doc = store.exportConfiguration();
    check(doc.ok());
    json d = std::move(*doc);
    d.erase("exported_ms");
    return d;
}

fs::Store& store() {
    static const std::string path =
        (std::filesystem::temp_directory_path() / ("fima-fuzz-settings-" + std::to_string(::getpid()) + ".db"))
            .string();
    static std::unique_ptr<fs::Store> s = [] {
        for (const char* suffix : {"", "-wal", "-shm"})
            std::filesystem::remove(path + suffix);
        auto opened = fs::Store::open(path);
        check(opened.ok());
        return std::move(*opened);
    }();
    return *s;
}

void checkSettings(fs::Store& s, const json& doc) {
    if (!doc.is_object()) return;
    fs::SettingMap values;
    for (const auto& [key, value] : doc.items()) {
        values[key] = value;
        // Every rule on every value given, the key's own and the others'.
        for (const auto& spec : fs::settingSpecs()) {
            auto valid = fs::validateSetting(spec, value);
            if (!valid) continue;
            auto again = fs::validateSetting(spec, *valid);
            check(again.ok() && *again == *valid);
        }
    }
    auto effective = s.settings();
    check(effective.ok());
    const auto before = *effective;
    const auto set = s.setSettings(values);
    auto after = s.settings();
    check(after.ok());
    if (!set) {
        check(*after == before);
        return;
    }
    for (const auto& [key, value] : values) {
        auto valid = fs::validateSetting(key, value);
        check(valid.ok() && (*after)[key] == *valid);
    }
    check(fs::validateSettings(*after).ok());
}

void checkCalibration(const json& doc) {
    if (!fs::validateCalibrationJson(doc)) return;
    check(fs::validateCalibrationJson(json::parse(doc.dump())).ok());
}

void checkRestore(fs::Store& s, const json& doc) {
    const json before = exported(s);
    if (!s.importConfiguration(doc)) {
        check(exported(s) == before);
        return;
    }
    const json first = exported(s);
    json again = first;
    again["exported_ms"] = 0;
    check(s.importConfiguration(again).ok());
    check(exported(s) == first);
}

} // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
    // As every body and file from outside is parsed (fuzz_bounded_json fuzzes that parser itself).
    auto parsed = fima::parseBoundedJson(std::string_view(reinterpret_cast<const char*>(data), size));
    if (!parsed) return 0;
    const json doc = std::move(*parsed);
    fs::Store& s = store();
    check(s.importConfiguration(baseline()).ok());
    checkSettings(s, doc);
    checkCalibration(doc);
    if (doc.is_object() && doc.contains("calibration")) checkCalibration(doc["calibration"]);
    checkRestore(s, doc);
    return 0;
}
