// fima client: connect to a reader's binary stream (docs/protocol.md) and print its results.
#pragma once

#include <CLI/CLI.hpp>

#include <cstdint>
#include <optional>
#include <string>

#include "core/common/expected.hpp"

namespace fima::app {

void addClientCommand(CLI::App& app, int& exit_code);

// "HOST", "HOST:PORT", "[V6ADDR]" or "[V6ADDR]:PORT" -> host and port (default_port where none).
// Errors: an empty host, a port that is not 1-65535, unbalanced brackets.
struct HostPort {
    std::string host;
    std::uint16_t port = 0;
};
[[nodiscard]] Expected<HostPort> parseHostPort(const std::string& text, std::uint16_t default_port);

} // namespace fima::app
