#include "server/light/pwm_light.hpp"

#include <cerrno>
#include <charconv>
#include <cmath>
#include <fstream>
#include <system_error>
#include <thread>

#include <fcntl.h>
#include <unistd.h>

#include "server/light/light_state.hpp"

namespace fima::server {

namespace fs = std::filesystem;

Status writeSysfs(const fs::path& file, const std::string& value) {
    // One write(2) of the whole value: sysfs takes an attribute in a single write and answers
    // EINVAL or EACCES to that write, which a buffered stream would hide.
    const int fd = ::open(file.c_str(), O_WRONLY | O_CLOEXEC | O_TRUNC); // NOLINT(cppcoreguidelines-pro-type-vararg)
    if (fd < 0) {
        const int e = errno;
        std::string hint = (e == EACCES || e == EPERM) ? " (a udev rule must give the service user the PWM files: "
                                                         "docs/camera-and-light.md)"
                                                       : "";
        return ioError("cannot open " + file.string() + ": " + std::generic_category().message(e) + hint);
    }
    const std::string line = value + "\n";
    const ssize_t n = ::write(fd, line.data(), line.size());
    const int e = errno;
    ::close(fd);
    if (n != static_cast<ssize_t>(line.size())) {
        return ioError("writing '" + value + "' to " + file.string() + ": " +
                       (n < 0 ? std::generic_category().message(e) : "short write"));
    }
    return Done{};
}

Expected<long long> readSysfsInt(const fs::path& file) {
    std::ifstream in(file);
    std::string text;
    if (!in || !std::getline(in, text)) return ioError("cannot read " + file.string());
    while (!text.empty() && (text.back() == '\n' || text.back() == ' ' || text.back() == '\r'))
        text.pop_back();
    long long v = 0;
    const auto [end, ec] = std::from_chars(text.data(), text.data() + text.size(), v);
    if (ec != std::errc{} || end != text.data() + text.size() || v < 0) {
        return invalidArgument(file.string() + " holds '" + text + "', not a non-negative integer");
    }
    return v;
}

Expected<std::unique_ptr<PwmLight>> PwmLight::open(const PwmOptions& o) {
    using namespace std::chrono_literals;
    if (o.period < 1us || o.period > 1s) return invalidArgument("PWM period must be in 1 µs..1 s");
    if (o.export_wait < 0ms || o.export_wait > 10s) return invalidArgument("PWM export wait must be in 0..10 s");
    const fs::path chip = o.root / ("pwmchip" + std::to_string(o.chip));
    std::error_code ec;
    if (!fs::is_directory(chip, ec)) {
        return ioError("no PWM chip " + chip.string() + " (is the PWM overlay or driver loaded?)");
    }
    auto npwm = readSysfsInt(chip / "npwm");
    if (!npwm) return npwm.error();
    if (o.channel >= *npwm) {
        return invalidArgument("PWM channel " + std::to_string(o.channel) + " does not exist: " + chip.string() +
                               " has " + std::to_string(*npwm));
    }
    const fs::path dir = chip / ("pwm" + std::to_string(o.channel));
    if (!fs::is_directory(dir, ec)) {
        if (auto s = writeSysfs(chip / "export", std::to_string(o.channel)); !s) return s.error();
        // The kernel creates the directory at once; udev may need a moment to give us its files.
        const auto deadline = std::chrono::steady_clock::now() + o.export_wait;
        while (!(fs::is_directory(dir, ec) && ::access((dir / "period").c_str(), W_OK) == 0) &&
               std::chrono::steady_clock::now() < deadline)
            std::this_thread::sleep_for(10ms);
        if (!fs::is_directory(dir, ec)) {
            return ioError("PWM channel " + dir.string() + " did not appear after writing " +
                           std::to_string(o.channel) + " to " + (chip / "export").string());
        }
    }
    std::unique_ptr<PwmLight> light(new PwmLight(o, dir));
    if (auto s = light->write("enable", "0"); !s) return s.error();
    if (auto s = light->write("duty_cycle", "0"); !s) return s.error();
    if (auto s = light->write("period", std::to_string(o.period.count())); !s) return s.error();
    return light;
}

PwmLight::PwmLight(PwmOptions options, fs::path channel_dir)
    : options_(std::move(options)), dir_(std::move(channel_dir)) {}

PwmLight::~PwmLight() { (void)write("enable", "0"); }

std::string PwmLight::id() const { return "pwm:" + dir_.string(); }

Status PwmLight::write(const std::string& file, const std::string& value) const {
    return writeSysfs(dir_ / file, value);
}

Status PwmLight::apply(const LightState& state) {
    if (auto valid = validateLightState(state); !valid) return valid.error();
    if (state.strobe) return invalidArgument("a PWM light cannot strobe with the exposure: use a GPIO light");
    if (!state.enabled) {
        if (auto s = write("enable", "0"); !s) return s;
        state_ = state;
        return Done{};
    }
    const std::chrono::nanoseconds duty{std::llround(state.brightness * static_cast<double>(options_.period.count()))};
    if (auto s = write("duty_cycle", std::to_string(duty.count())); !s) return s;
    duty_ = duty;
    if (auto s = write("enable", "1"); !s) return s;
    state_ = state;
    return Done{};
}

} // namespace fima::server
