// Which cameras a reader runs (docs/server.md "Several cameras"): `fima serve --camera` repeated,
// or the stored camera.device, each entry `[NAME=]SPEC`, entries separated by ';'. Cameras are
// numbered 1..N in that order.
//   SPEC: sim (the simulated IR camera), replay:<folder or file>, a V4L2 device /dev/..., and on
//         the command line also a replay folder or file given as a plain path.
//   NAME: 1 to 32 letters, digits, '_' or '-', starting with a letter; "camera<k>" when not
//         given. A SPEC whose text before its first '=' holds a '/' has no NAME (a path with '=').
// Refused: no camera, more than kMaxCameras, a name given twice, one V4L2 device twice (a device
// streams to one reader), an empty SPEC or one with control characters or over 255 bytes.
// Thread-safety: pure functions; reentrant.
#pragma once

#include <string>
#include <string_view>
#include <vector>

#include "core/common/expected.hpp"

namespace fima::server {

// The cameras one reader runs at most (docs/server.md "Several cameras"): two to four on the
// paper's Cortex-A72.
inline constexpr int kMaxCameras = 4;

struct CameraEntry {
    int number = 1;   // 1..kMaxCameras
    std::string name; // as given, or camera<number>
    std::string spec; // as given (with its replay: prefix, if any)
};

// Which forms of SPEC are accepted: the stored setting names replays with replay: only.
enum class CameraSpecForm { CommandLine, Stored };

// `items`: each a list of one or more entries (a --camera each, or the one stored value).
[[nodiscard]] Expected<std::vector<CameraEntry>> parseCameraList(const std::vector<std::string>& items,
                                                                 CameraSpecForm form);

// The entries as the stored setting holds them ("front=/dev/video0;rear=/dev/video2"; a name is
// written only when it is not the default).
[[nodiscard]] std::string formatCameraList(const std::vector<CameraEntry>& cameras);

} // namespace fima::server
