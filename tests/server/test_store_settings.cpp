#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <set>
#include <sstream>
#include <tuple>

#include "core/pose/docking.hpp"
#include "server/store/store.hpp"
#include "tests/support/store_test_support.hpp"

using fima::server::SettingMap;
using fima::server::SettingType;
using fima::server::Store;
using fima::server::testing::readFile;
using fima::server::testing::TempDir;
using nlohmann::json;

namespace {

std::unique_ptr<Store> openStore(const TempDir& dir) {
    auto store = Store::open(dir.file("fima.db"));
    EXPECT_TRUE(store.ok()) << (store ? "" : store.error().message);
    return store ? std::move(*store) : nullptr;
}

// The spec types a key of C++ type T may have.
template <typename T>
std::set<SettingType> typesFor(fima::server::SettingKey<T> /*key*/) {
    if constexpr (std::is_same_v<T, std::int64_t>)
        return {SettingType::Int};
    else if constexpr (std::is_same_v<T, double>)
        return {SettingType::Double};
    else if constexpr (std::is_same_v<T, bool>)
        return {SettingType::Bool};
    else if constexpr (std::is_same_v<T, std::string>)
        return {SettingType::String, SettingType::Enum};
    else
        return {SettingType::Json};
}

} // namespace

// The one schema (server/store/settings.hpp): every typed key has its spec, of its type, and every
// spec has its key; each has a label, a group with a label of its own, and a default that passes
// its rule and reads back through the typed key.
TEST(SettingsSchema, EveryKeyHasItsSpecOfItsTypeAndEverySpecAKey) {
    std::set<std::string> keys;
    const auto check = [&](const auto& key) {
        const fima::server::SettingSpec* spec = fima::server::findSetting(key.name);
        ASSERT_NE(spec, nullptr) << key.name;
        EXPECT_TRUE(typesFor(key).contains(spec->type)) << key.name;
        EXPECT_TRUE(keys.insert(std::string(key.name)).second) << key.name << " twice in setting::kAll";
        EXPECT_FALSE(spec->label.empty()) << key.name;
        const auto group = fima::server::settingGroup(spec->key);
        EXPECT_NE(fima::server::settingGroupLabel(group), group) << key.name << ": no label for its group";
        EXPECT_TRUE(fima::server::validateSetting(*spec, spec->default_value).ok()) << key.name;
        EXPECT_EQ(json(fima::server::defaultOf(key)), spec->default_value) << key.name;
        EXPECT_EQ(json(fima::server::valueIn(fima::server::defaultSettings(), key)), spec->default_value);
    };
    std::apply([&](const auto&... key) { (check(key), ...); }, fima::server::setting::kAll);
    EXPECT_EQ(keys.size(), fima::server::settingSpecs().size()) << "a spec without its key in setting::kAll";
    std::set<std::string> labels;
    for (const auto& spec : fima::server::settingSpecs())
        EXPECT_TRUE(labels.insert(spec.label).second) << spec.key << ": label '" << spec.label << "' twice";
}

// docs/store.md §3 lists every setting as the schema declares it: key, label, type, default and
// when a change applies (the document was a second copy that drifted: pose.* said "applied live"
// while the web API said "restart").
TEST(SettingsSchema, TheStoreDocumentListsTheSchema) {
    std::ifstream in(std::filesystem::path(FIMA_SOURCE_DIR) / "docs" / "store.md");
    ASSERT_TRUE(in.good());
    std::set<std::string> listed;
    std::string line;
    while (std::getline(in, line)) {
        if (!line.starts_with("| `")) continue;
        std::vector<std::string> cells;
        std::stringstream row(line.substr(1));
        for (std::string cell; std::getline(row, cell, '|');) {
            const auto first = cell.find_first_not_of(' ');
            cells.push_back(first == std::string::npos ? ""
                                                       : cell.substr(first, cell.find_last_not_of(' ') - first + 1));
        }
        if (cells.size() != 7) continue; // another table of the document
        const std::string key = cells[0].substr(1, cells[0].size() - 2);
        const fima::server::SettingSpec* spec = fima::server::findSetting(key);
        ASSERT_NE(spec, nullptr) << "docs/store.md lists '" << key << "', which is no setting";
        listed.insert(key);
        EXPECT_EQ(cells[1], spec->label) << key;
        EXPECT_EQ(cells[2], fima::server::settingTypeName(spec->type)) << key;
        EXPECT_EQ(cells[5], fima::server::settingApplyName(spec->apply)) << key;
        if (spec->type != SettingType::Json) {
            ASSERT_GE(cells[3].size(), 2U) << key;
            const std::string shown = cells[3].substr(1, cells[3].size() - 2);
            const json documented = spec->type == SettingType::String || spec->type == SettingType::Enum
                                        ? json(shown == "\"\"" ? "" : shown)
                                        : json::parse(shown);
            EXPECT_EQ(documented, spec->default_value) << key;
        }
    }
    EXPECT_EQ(listed.size(), fima::server::settingSpecs().size()) << "docs/store.md §3 misses a setting";
    EXPECT_TRUE(fima::server::validateSettings(fima::server::defaultSettings()).ok());
}

// findValue checks a value by the schema (the key and its rule in the error); absent is none.
TEST(SettingsSchema, FindValueChecksByTheSchema) {
    namespace setting = fima::server::setting;
    const SettingMap values{{"camera.fps", 30}, {"camera.width", 99}, {"light.mode", "on"}};
    auto fps = fima::server::findValue(values, setting::kCameraFps);
    ASSERT_TRUE(fps.ok());
    EXPECT_EQ(fps->value_or(0), 30);
    auto width = fima::server::findValue(values, setting::kCameraWidth);
    ASSERT_FALSE(width.ok());
    EXPECT_EQ(width.error().message, "camera.width: 99 is not allowed (out of range): an integer from 160 to 4096");
    auto gain = fima::server::findValue(values, setting::kCameraGainDb);
    ASSERT_TRUE(gain.ok());
    EXPECT_FALSE(gain->has_value());
    EXPECT_TRUE(fima::server::holds(values, setting::kLightMode));
    EXPECT_FALSE(fima::server::holds(values, setting::kLightStrobeUs));
}

TEST(StoreSettings, DefaultsUntilSetThenTypedValues) {
    TempDir dir;
    auto store = openStore(dir);
    ASSERT_TRUE(store);
    EXPECT_EQ(*store->setting(fima::server::setting::kCameraFps), 60);
    EXPECT_EQ(*store->setting(fima::server::setting::kLightMode), "strobe");
    EXPECT_TRUE(*store->setting(fima::server::setting::kDetectorIdentifyByArucoPair));
    EXPECT_DOUBLE_EQ(*store->setting(fima::server::setting::kPatternSizeMm), 50.0);

    ASSERT_TRUE(store->setSetting("camera.fps", 30));
    ASSERT_TRUE(store->setSetting("light.mode", "on"));
    ASSERT_TRUE(store->setSetting("pattern.size_mm", 72.5));
    ASSERT_TRUE(store->setSetting("detector.identify_by_aruco_pair", false));
    ASSERT_TRUE(store->setSetting("web.bind", "::"));
    store.reset();

    store = openStore(dir); // the values are in the file, not in memory
    ASSERT_TRUE(store);
    EXPECT_EQ(*store->setting(fima::server::setting::kCameraFps), 30);
    EXPECT_EQ(*store->setting(fima::server::setting::kLightMode), "on");
    EXPECT_DOUBLE_EQ(*store->setting(fima::server::setting::kPatternSizeMm), 72.5);
    EXPECT_FALSE(*store->setting(fima::server::setting::kDetectorIdentifyByArucoPair));
    EXPECT_EQ(*store->setting(fima::server::setting::kWebBind), "::");
    // A typed read of a key by another type does not compile (setting::kLightMode is a string).

    auto list = store->listSettings();
    ASSERT_TRUE(list);
    ASSERT_EQ(list->size(), fima::server::settingSpecs().size());
    for (const auto& s : *list) {
        const bool changed = s.spec->key == "camera.fps" || s.spec->key == "light.mode" ||
                             s.spec->key == "pattern.size_mm" || s.spec->key == "detector.identify_by_aruco_pair" ||
                             s.spec->key == "web.bind";
        EXPECT_EQ(s.is_default, !changed) << s.spec->key;
        if (!changed) { EXPECT_EQ(s.value, s.spec->default_value) << s.spec->key; }
    }

    ASSERT_TRUE(store->resetSetting("camera.fps"));
    EXPECT_EQ(*store->setting(fima::server::setting::kCameraFps), 60);
}

TEST(StoreSettings, ValidationErrorsNameTheKeyAndTheRule) {
    TempDir dir;
    auto store = openStore(dir);
    ASSERT_TRUE(store);
    struct Case {
        const char* key;
        json value;
        const char* expect; // part of the message
    };
    const Case cases[] = {
        {"camera.fps", 500, "camera.fps: 500 is not allowed (out of range): an integer from 1 to 240"},
        {"camera.fps", 30.5, "not an integer"},
        {"camera.fps", "30", "not an integer"},
        {"camera.width", json(std::uint64_t{1} << 63), "out of range"},
        {"camera.gain_db", -1.0, "a number from 0 to 48"},
        {"light.mode", "blink", "one of off, on, strobe"},
        {"detector.identify_by_aruco_pair", 1, "true or false"},
        {"web.bind", "localhost", "not an IP address"},
        {"camera.device", "/etc/passwd", "is not a camera"},
        {"camera.device", std::string(300, 'a'), "longer than 255 bytes"},
        {"camera.device", "sim\n", "control character"},
        {"docking.geometry", json{{"target", {{"yaw_deg", 400}}}}, "docking.geometry: "},
        {"no.such.key", 1, "unknown setting 'no.such.key'"},
    };
    for (const auto& c : cases) {
        auto s = store->setSetting(c.key, c.value);
        ASSERT_FALSE(s.ok()) << c.key << " " << c.value.dump();
        EXPECT_NE(s.error().message.find(c.expect), std::string::npos) << s.error().message;
        EXPECT_EQ(s.error().code, fima::Error::Code::InvalidArgument);
    }
    EXPECT_EQ(*store->setting(fima::server::setting::kCameraFps), 60); // nothing was stored
}

// web.host_names (the Host header's allowed names, docs/security.md): DNS names only, bounded.
TEST(StoreSettings, HostNamesAreDnsNamesAndBounded) {
    using fima::server::validateSetting;
    EXPECT_TRUE(validateSetting("web.host_names", "").ok());
    EXPECT_TRUE(validateSetting("web.host_names", "reader-07.plant.example,reader-07").ok());
    EXPECT_TRUE(validateSetting("web.host_names", "a,,b,").ok()); // empty parts are skipped
    EXPECT_FALSE(validateSetting("web.host_names", "a\nb").ok()); // control characters: every string's rule
    for (const char* bad : {"reader 07", "reader/07", "reader:8080", "évil.example"}) {
        auto r = validateSetting("web.host_names", bad);
        ASSERT_FALSE(r.ok()) << bad;
        EXPECT_NE(r.error().message.find("not a DNS name"), std::string::npos) << r.error().message;
    }
    std::string seventeen;
    for (int i = 0; i < 17; ++i)
        seventeen += "n" + std::to_string(i) + ",";
    EXPECT_FALSE(validateSetting("web.host_names", seventeen).ok());
    EXPECT_FALSE(validateSetting("web.host_names", std::string(1025, 'a')).ok());
    EXPECT_FALSE(validateSetting("web.host_names", std::string(254, 'a')).ok());
    EXPECT_FALSE(validateSetting("web.host_names", 5).ok());
}

TEST(StoreSettings, SetManyIsAllOrNothing) {
    TempDir dir;
    auto store = openStore(dir);
    ASSERT_TRUE(store);
    ASSERT_TRUE(store->setSettings({{"camera.width", 1920}, {"camera.height", 1080}}));
    // One bad value refuses the whole change.
    auto s = store->setSettings({{"camera.width", 640}, {"camera.height", 480}, {"camera.fps", 0}});
    ASSERT_FALSE(s.ok());
    EXPECT_NE(s.error().message.find("camera.fps"), std::string::npos);
    EXPECT_EQ(*store->setting(fima::server::setting::kCameraWidth), 1920);
    EXPECT_EQ(*store->setting(fima::server::setting::kCameraHeight), 1080);
    // A rule across keys: the three listeners need three ports.
    s = store->setSettings({{"camera.width", 640}, {"modbus.port", 8080}});
    ASSERT_FALSE(s.ok());
    EXPECT_NE(s.error().message.find("modbus.port and web.port are both 8080"), std::string::npos) << s.error().message;
    EXPECT_EQ(*store->setting(fima::server::setting::kCameraWidth), 1920);
    // Swapping two ports in one change is fine, though each step alone would collide.
    ASSERT_TRUE(store->setSettings({{"web.port", 1502}, {"modbus.port", 8080}}));
    EXPECT_EQ(*store->setting(fima::server::setting::kModbusPort), 8080);
    // Resetting web.port to 8080 would now collide with modbus.port.
    EXPECT_FALSE(store->resetSetting("web.port").ok());
}

TEST(StoreSettings, DockingGeometryIsValidatedAndStoredNormalised) {
    TempDir dir;
    auto store = openStore(dir);
    ASSERT_TRUE(store);
    const json partial = {{"target", {{"offset_mm", {0, -300, 400}}, {"yaw_deg", 10}}}};
    ASSERT_TRUE(store->setSetting("docking.geometry", partial));
    auto stored = store->setting("docking.geometry");
    ASSERT_TRUE(stored);
    auto geometry = fima::pose::dockingGeometryFromJson(*stored);
    ASSERT_TRUE(geometry);
    EXPECT_EQ(geometry->target.offset_mm[2], 400);
    EXPECT_EQ(geometry->target.yaw_deg, 10);
    EXPECT_TRUE(stored->contains("camera")); // the missing half filled with its defaults
    EXPECT_FALSE(store->setSetting("docking.geometry", json::array({1, 2})).ok());
}
