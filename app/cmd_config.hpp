// fima config: the store's administration command (docs/store.md, "Command line: fima config"):
// settings, camera calibrations, the marker registry, the event log, configuration export and
// import, and whole-file backups of the store a `fima serve` reads.
#pragma once

#include <CLI/CLI.hpp>

namespace fima::app {

void addConfigCommand(CLI::App& app, int& exit_code);

} // namespace fima::app
