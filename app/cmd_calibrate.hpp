// fima calibrate: camera intrinsics and lens distortion from images of a ChArUco board.
#pragma once

#include <CLI/CLI.hpp>

namespace fima::app {

// Registers the subcommand on `app`; when it is chosen, its exit code is stored in `exit_code`.
void addCalibrateCommand(CLI::App& app, int& exit_code);

} // namespace fima::app
