#include <gtest/gtest.h>

#include <condition_variable>
#include <filesystem>
#include <fstream>
#include <mutex>
#include <random>

#include "server/light/gpio_light.hpp"
#include "server/light/light_driver.hpp"
#include "server/light/pwm_light.hpp"
#include "server/light/simulated_light.hpp"
#include "tests/server/fake_gpio_line.hpp"

using namespace fima::server;
using namespace std::chrono_literals;
namespace fs = std::filesystem;

TEST(SimulatedLight, IlluminationFollowsTheState) {
    SimulatedLight light;
    EXPECT_EQ(light.illumination(1000us), 0.0); // off by default: a dark frame
    ASSERT_TRUE(light.apply({true, 0.4, false, 0us}).ok());
    EXPECT_DOUBLE_EQ(light.illumination(1000us), 0.4);
    ASSERT_TRUE(light.apply({true, 1.0, true, 250us}).ok());
    EXPECT_DOUBLE_EQ(light.illumination(1000us), 0.25); // a quarter of the exposure lit
    EXPECT_DOUBLE_EQ(light.illumination(100us), 1.0);   // the exposure ends the pulse
    light.onExposureStart();
    EXPECT_EQ(light.pulses(), 1U);
    // Refused states leave the light as it was.
    EXPECT_FALSE(light.apply({true, 1.5, false, 0us}).ok());
    EXPECT_FALSE(light.apply({true, std::nan(""), false, 0us}).ok());
    EXPECT_FALSE(light.apply({true, 1.0, true, 0us}).ok());
    EXPECT_TRUE(light.state().strobe);
}

using fima::server::testing::FakeLine;
using fima::server::testing::LineLog;

TEST(GpioLight, SteadyOnAndOff) {
    auto log = std::make_shared<LineLog>();
    {
        GpioLight light(std::make_unique<FakeLine>(log));
        EXPECT_EQ(light.id(), "gpio:fake line 3");
        ASSERT_TRUE(light.apply({true, 1.0, false, 0us}).ok());
        ASSERT_TRUE(light.apply({false, 1.0, false, 0us}).ok());
        auto dim = light.apply({true, 0.5, false, 0us});
        ASSERT_FALSE(dim.ok());
        EXPECT_NE(dim.error().message.find("PWM"), std::string::npos);
        EXPECT_FALSE(light.state().enabled);
        light.onExposureStart(); // not strobing: nothing
        log->fail = true;
        EXPECT_FALSE(light.apply({true, 1.0, false, 0us}).ok());
        EXPECT_EQ(light.lineErrors(), 1U);
        log->fail = false;
    }
    const std::vector<bool> expected{true, false, false}; // on, off, and off when destroyed
    EXPECT_EQ(log->levels, expected);
}

TEST(GpioLight, StrobePulsesAtEachExposureStart) {
    auto log = std::make_shared<LineLog>();
    GpioLight light(std::make_unique<FakeLine>(log));
    ASSERT_TRUE(light.apply({true, 1.0, true, 300us}).ok()); // strobe: low between pulses
    light.onExposureStart();
    ASSERT_TRUE(log->waitFor(3)); // low, high, low again after the pulse
    light.onExposureStart();
    ASSERT_TRUE(log->waitFor(5));
    // The light's lock before the log's, never the other way round: the light holds its own
    // lock while it drives the line (which takes the log's).
    EXPECT_EQ(light.pulses(), 2U);
    const std::lock_guard lock(log->mutex);
    const std::vector<bool> expected{false, true, false, true, false};
    EXPECT_EQ(log->levels, expected);
}

TEST(GpioLight, AMissingChipIsAClearError) {
    GpioLineOptions o;
    o.chip = "fima-no-such-gpiochip";
    auto line = openGpioLine(o);
    ASSERT_FALSE(line.ok());
    EXPECT_NE(line.error().message.find("fima-no-such-gpiochip"), std::string::npos) << line.error().message;
    o.chip = "";
    EXPECT_FALSE(openGpioLine(o).ok());
}

namespace {

// A sysfs PWM tree in a temporary folder: pwmchip0 with `npwm` channels, `exported` already there.
struct PwmTree {
    fs::path root;
    explicit PwmTree(const std::string& npwm, std::initializer_list<int> exported) {
        root = fs::temp_directory_path() / ("fima-pwm-" + std::to_string(std::random_device{}()));
        fs::create_directories(root / "pwmchip0");
        put("pwmchip0/npwm", npwm);
        put("pwmchip0/export", "");
        for (int ch : exported) {
            const std::string d = "pwmchip0/pwm" + std::to_string(ch);
            fs::create_directories(root / d);
            put(d + "/period", "0");
            put(d + "/duty_cycle", "0");
            put(d + "/enable", "0");
        }
    }
    ~PwmTree() { fs::remove_all(root); }
    PwmTree(const PwmTree&) = delete;
    PwmTree& operator=(const PwmTree&) = delete;
    PwmTree(PwmTree&&) = delete;
    PwmTree& operator=(PwmTree&&) = delete;
    void put(const std::string& rel, const std::string& text) const { std::ofstream(root / rel) << text; }
    [[nodiscard]] std::string get(const std::string& rel) const {
        std::ifstream in(root / rel);
        std::string s;
        std::getline(in, s);
        return s;
    }
};

} // namespace

TEST(PwmLight, WritesPeriodDutyAndEnable) {
    PwmTree tree("2\n", {1});
    PwmOptions o;
    o.root = tree.root;
    o.channel = 1;
    o.period = 40000ns;
    auto light = PwmLight::open(o);
    ASSERT_TRUE(light.ok()) << light.error().message;
    EXPECT_EQ(tree.get("pwmchip0/pwm1/period"), "40000");
    EXPECT_EQ(tree.get("pwmchip0/pwm1/enable"), "0");
    ASSERT_TRUE((*light)->apply({true, 0.25, false, 0us}).ok());
    EXPECT_EQ(tree.get("pwmchip0/pwm1/duty_cycle"), "10000");
    EXPECT_EQ(tree.get("pwmchip0/pwm1/enable"), "1");
    ASSERT_TRUE((*light)->apply({false, 0.25, false, 0us}).ok());
    EXPECT_EQ(tree.get("pwmchip0/pwm1/enable"), "0");
    auto strobe = (*light)->apply({true, 1.0, true, 100us});
    ASSERT_FALSE(strobe.ok());
    EXPECT_NE(strobe.error().message.find("GPIO"), std::string::npos);
    EXPECT_FALSE((*light)->apply({true, -0.1, false, 0us}).ok());
    EXPECT_EQ(tree.get("pwmchip0/pwm1/enable"), "0");
    ASSERT_TRUE((*light)->apply({true, 1.0, false, 0us}).ok());
    light->reset(); // switched off when closed
    EXPECT_EQ(tree.get("pwmchip0/pwm1/enable"), "0");
}

TEST(PwmLight, ExportsAChannelAndReportsWhatIsMissing) {
    PwmTree tree("2\n", {});
    PwmOptions o;
    o.root = tree.root;
    o.channel = 1;
    o.export_wait = 0ms;
    auto light = PwmLight::open(o); // no kernel here: the channel never appears
    ASSERT_FALSE(light.ok());
    EXPECT_EQ(tree.get("pwmchip0/export"), "1");
    EXPECT_NE(light.error().message.find("did not appear"), std::string::npos);

    o.channel = 2;
    auto past = PwmLight::open(o);
    ASSERT_FALSE(past.ok());
    EXPECT_NE(past.error().message.find("has 2"), std::string::npos) << past.error().message;
    o.chip = 5;
    auto nochip = PwmLight::open(o);
    ASSERT_FALSE(nochip.ok());
    EXPECT_NE(nochip.error().message.find("pwmchip5"), std::string::npos);
    o.chip = 0;
    o.channel = 0;
    o.period = 0ns;
    EXPECT_FALSE(PwmLight::open(o).ok());

    PwmTree garbage("two\n", {0});
    PwmOptions g;
    g.root = garbage.root;
    auto bad = PwmLight::open(g);
    ASSERT_FALSE(bad.ok());
    EXPECT_NE(bad.error().message.find("not a non-negative integer"), std::string::npos);
}

// light.driver and its device settings: parsed and checked by key; gpio and pwm open the light
// they name; a device that cannot be opened is an error naming the driver, device and reason.
TEST(LightDriver, SettingsChooseAndOpenTheLight) {
    auto d = lightDriverFrom({});
    ASSERT_TRUE(d.ok());
    EXPECT_EQ(d->driver, LightDriver::Auto);
    d = lightDriverFrom({{"light.driver", "gpio"},
                         {"light.gpio_chip", "gpiochip2"},
                         {"light.gpio_line", 17},
                         {"light.gpio_active_low", true}});
    ASSERT_TRUE(d.ok()) << d.error().message;
    EXPECT_EQ(d->driver, LightDriver::Gpio);
    EXPECT_EQ(d->gpio.chip, "gpiochip2");
    EXPECT_EQ(d->gpio.offset, 17U);
    EXPECT_TRUE(d->gpio.active_low);
    for (const auto& [key, value] : std::vector<std::pair<std::string, nlohmann::json>>{{"light.driver", "laser"},
                                                                                        {"light.gpio_line", -1},
                                                                                        {"light.pwm_channel", 64},
                                                                                        {"light.gpio_active_low", 1}}) {
        auto bad = lightDriverFrom({{key, value}});
        ASSERT_FALSE(bad.ok()) << key;
        EXPECT_NE(bad.error().message.find(key), std::string::npos) << bad.error().message;
    }

    // GPIO through the seam: the line asked for is the one configured.
    auto log = std::make_shared<fima::server::testing::LineLog>();
    GpioLineOptions asked;
    auto light = openHardwareLight(*d, [&](const GpioLineOptions& o) -> fima::Expected<std::unique_ptr<GpioLine>> {
        asked = o;
        return std::unique_ptr<GpioLine>(std::make_unique<fima::server::testing::FakeLine>(log));
    });
    ASSERT_TRUE(light.ok()) << light.error().message;
    EXPECT_EQ(asked.chip, "gpiochip2");
    EXPECT_EQ(asked.offset, 17U);
    ASSERT_TRUE((*light)->apply({true, 1.0, false, {}}).ok());
    ASSERT_TRUE(log->waitFor(1));

    // A chip that is not there: the real libgpiod's error, with the driver and the line named.
    d->gpio.chip = "fima-no-such-gpiochip";
    auto missing = openHardwareLight(*d);
    ASSERT_FALSE(missing.ok());
    EXPECT_NE(missing.error().message.find("light.driver gpio: fima-no-such-gpiochip line 17"), std::string::npos)
        << missing.error().message;

    // PWM on a sysfs tree of its own; a channel past npwm is refused by name.
    PwmTree tree("2", {1});
    LightDriverOptions pwm;
    pwm.driver = LightDriver::Pwm;
    pwm.pwm.root = tree.root;
    pwm.pwm.channel = 1;
    auto dimmed = openHardwareLight(pwm);
    ASSERT_TRUE(dimmed.ok()) << dimmed.error().message;
    ASSERT_TRUE((*dimmed)->apply({true, 0.5, false, {}}).ok());
    EXPECT_EQ(tree.get("pwmchip0/pwm1/enable"), "1");
    pwm.pwm.channel = 5;
    auto past = openHardwareLight(pwm);
    ASSERT_FALSE(past.ok());
    EXPECT_NE(past.error().message.find("light.driver pwm: pwmchip0 channel 5"), std::string::npos)
        << past.error().message;
    LightDriverOptions simulated;
    simulated.driver = LightDriver::Simulated;
    EXPECT_FALSE(openHardwareLight(simulated).ok());
}
