#include <gtest/gtest.h>

#include <filesystem>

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

} // namespace

TEST(StoreSettings, DefaultsUntilSetThenTypedValues) {
    TempDir dir;
    auto store = openStore(dir);
    ASSERT_TRUE(store);
    EXPECT_EQ(*store->settingInt("camera.fps"), 60);
    EXPECT_EQ(*store->settingString("light.mode"), "strobe");
    EXPECT_TRUE(*store->settingBool("detector.identify_by_aruco_pair"));
    EXPECT_DOUBLE_EQ(*store->settingDouble("pattern.size_mm"), 50.0);

    ASSERT_TRUE(store->setSetting("camera.fps", 30));
    ASSERT_TRUE(store->setSetting("light.mode", "on"));
    ASSERT_TRUE(store->setSetting("pattern.size_mm", 72.5));
    ASSERT_TRUE(store->setSetting("detector.identify_by_aruco_pair", false));
    ASSERT_TRUE(store->setSetting("web.bind", "::"));
    store.reset();

    store = openStore(dir); // the values are in the file, not in memory
    ASSERT_TRUE(store);
    EXPECT_EQ(*store->settingInt("camera.fps"), 30);
    EXPECT_EQ(*store->settingString("light.mode"), "on");
    EXPECT_DOUBLE_EQ(*store->settingDouble("pattern.size_mm"), 72.5);
    EXPECT_FALSE(*store->settingBool("detector.identify_by_aruco_pair"));
    EXPECT_EQ(*store->settingString("web.bind"), "::");
    EXPECT_FALSE(store->settingInt("light.mode").ok()); // typed accessors check the type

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
    EXPECT_EQ(*store->settingInt("camera.fps"), 60);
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
    EXPECT_EQ(*store->settingInt("camera.fps"), 60); // nothing was stored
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
    EXPECT_EQ(*store->settingInt("camera.width"), 1920);
    EXPECT_EQ(*store->settingInt("camera.height"), 1080);
    // A rule across keys: the three listeners need three ports.
    s = store->setSettings({{"camera.width", 640}, {"modbus.port", 8080}});
    ASSERT_FALSE(s.ok());
    EXPECT_NE(s.error().message.find("modbus.port and web.port are both 8080"), std::string::npos) << s.error().message;
    EXPECT_EQ(*store->settingInt("camera.width"), 1920);
    // Swapping two ports in one change is fine, though each step alone would collide.
    ASSERT_TRUE(store->setSettings({{"web.port", 1502}, {"modbus.port", 8080}}));
    EXPECT_EQ(*store->settingInt("modbus.port"), 8080);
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

TEST(StoreSettings, EveryKeyIsDocumented) {
    const auto doc = readFile((std::filesystem::path(FIMA_SOURCE_DIR) / "docs/store.md").string());
    ASSERT_FALSE(doc.empty());
    for (const auto& spec : fima::server::settingSpecs()) {
        const std::string row = "| `" + spec.key + "` | " + fima::server::settingTypeName(spec.type) + " | ";
        EXPECT_NE(doc.find(row), std::string::npos) << "docs/store.md has no row " << row;
        if (spec.type != SettingType::Json) {
            // A string bare ("sim"), but an empty one as "" (a blank cell would say nothing).
            const std::string def = !spec.default_value.is_string() ? spec.default_value.dump()
                                    : spec.default_value.get<std::string>().empty()
                                        ? "\"\""
                                        : spec.default_value.get<std::string>();
            EXPECT_NE(doc.find(row + "`" + def + "` |"), std::string::npos) << spec.key << " default " << def;
        }
        // Every default passes its own rule.
        EXPECT_TRUE(fima::server::validateSetting(spec, spec.default_value).ok()) << spec.key;
    }
    EXPECT_TRUE(fima::server::validateSettings(fima::server::defaultSettings()).ok());
}
