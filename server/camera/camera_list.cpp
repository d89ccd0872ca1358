#include "server/camera/camera_list.hpp"

#include <algorithm>

#include "core/common/trim.hpp"

namespace fima::server {
namespace {

constexpr std::size_t kMaxName = 32;
constexpr std::size_t kMaxSpec = 255;

bool validName(std::string_view name) {
    if (name.empty() || name.size() > kMaxName) return false;
    const auto letter = [](char c) { return (c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z'); };
    if (!letter(name.front())) return false;
    return std::all_of(name.begin(), name.end(),
                       [&](char c) { return letter(c) || (c >= '0' && c <= '9') || c == '_' || c == '-'; });
}

Status checkSpec(std::string_view spec, CameraSpecForm form, const std::string& which) {
    if (spec.empty()) return invalidArgument(which + ": no camera given");
    if (spec.size() > kMaxSpec) return invalidArgument(which + ": longer than 255 bytes");
    if (std::any_of(spec.begin(), spec.end(), [](unsigned char c) { return c < 0x20 || c == 0x7f; }))
        return invalidArgument(which + ": a control character");
    if (form == CameraSpecForm::CommandLine) return Done{};
    if (spec == "sim") return Done{};
    if (spec.starts_with("replay:") && spec.size() > 7) return Done{};
    if (spec.starts_with("/dev/") && spec.size() > 5) return Done{};
    return invalidArgument(which + ": '" + std::string(spec) +
                           "' is not a camera (sim, replay:<folder or file>, or a V4L2 device /dev/...)");
}

// The same V4L2 device however it is written ("/dev/video0" and "/dev/./video0" are not told
// apart: the device's own open fails for the second, and says so).
bool isDevice(std::string_view spec) { return spec.starts_with("/dev/"); }

} // namespace

Expected<std::vector<CameraEntry>> parseCameraList(const std::vector<std::string>& items, CameraSpecForm form) {
    std::vector<CameraEntry> out;
    for (const std::string& item : items) {
        std::string_view rest = item;
        while (true) {
            const auto end = rest.find(';');
            const std::string_view text = trimSpaces(rest.substr(0, end));
            const int number = static_cast<int>(out.size()) + 1;
            const std::string which = "camera " + std::to_string(number);
            if (number > kMaxCameras)
                return invalidArgument("more than " + std::to_string(kMaxCameras) + " cameras: a reader runs " +
                                       std::to_string(kMaxCameras) + " at most");
            CameraEntry e;
            e.number = number;
            std::string_view spec = text;
            if (const auto eq = text.find('='); eq != std::string_view::npos) {
                const std::string_view name = trimSpaces(text.substr(0, eq));
                if (name.find('/') == std::string_view::npos) {
                    if (!validName(name))
                        return invalidArgument(which + ": the name '" + std::string(name.substr(0, 40)) +
                                               "' must be 1 to 32 letters, digits, '_' or '-', starting with a letter");
                    e.name = std::string(name);
                    spec = trimSpaces(text.substr(eq + 1));
                }
            }
            if (auto s = checkSpec(spec, form, which); !s) return s.error();
            if (e.name.empty()) e.name = "camera" + std::to_string(number);
            e.spec = std::string(spec);
            for (const CameraEntry& earlier : out) {
                if (earlier.name == e.name)
                    return invalidArgument(which + " and camera " + std::to_string(earlier.number) +
                                           " are both named '" + e.name + "'");
                if (isDevice(e.spec) && earlier.spec == e.spec)
                    return invalidArgument(which + " and camera " + std::to_string(earlier.number) + " are both " +
                                           e.spec + ": a device streams to one reader");
            }
            out.push_back(std::move(e));
            if (end == std::string_view::npos) break;
            rest.remove_prefix(end + 1);
        }
    }
    if (out.empty()) return invalidArgument("no camera given");
    return out;
}

std::string formatCameraList(const std::vector<CameraEntry>& cameras) {
    std::string s;
    for (const CameraEntry& e : cameras) {
        if (!s.empty()) s += ';';
        if (e.name != "camera" + std::to_string(e.number)) s += e.name + '=';
        s += e.spec;
    }
    return s;
}

} // namespace fima::server
