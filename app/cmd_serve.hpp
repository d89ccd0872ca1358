// fima serve: the reader appliance (docs/deploy.md). With no arguments, the embedded default: the
// simulated IR camera, the store ./fima.db, Modbus on 127.0.0.1:1502, the stream on :5020.
#pragma once

#include <CLI/CLI.hpp>

namespace fima::app {

void addServeCommand(CLI::App& app, int& exit_code);

} // namespace fima::app
