// fima simulate: frames of the simulated IR camera written as a replay folder (docs/camera-and-light.md).
#pragma once

#include <CLI/CLI.hpp>

namespace fima::app {

void addSimulateCommand(CLI::App& app, int& exit_code);

} // namespace fima::app
