// dock_client: an AMR controller's loop over a FiMa-Reader's results (docs/protocol.md §8), built
// against the installed library (libfima-client-dev). Prints one line per RESULT.
//   dock_client HOST [PORT [COUNT]]     COUNT results, then exit 0 (default 0: for ever)
#include <charconv>
#include <cstdio>
#include <string_view>
#include <variant>

#include "client/stream_client.hpp"

using namespace fima::protocol::stream;

// A whole decimal number within [0, max], or -1.
static long number(std::string_view s, long max) {
    long v = -1;
    auto [end, ec] = std::from_chars(s.data(), s.data() + s.size(), v);
    return ec == std::errc() && end == s.data() + s.size() && v >= 0 && v <= max ? v : -1;
}

int main(int argc, char** argv) {
    const long port = argc > 2 ? number(argv[2], 65535) : kDefaultPort;
    const long count = argc > 3 ? number(argv[3], 1'000'000'000) : 0;
    if (argc < 2 || argc > 4 || port <= 0 || count < 0) {
        std::fprintf(stderr, "usage: dock_client HOST [PORT [COUNT]]\n");
        return 2;
    }
    StreamClient client({.connect_timeout = std::chrono::seconds(3),
                         .receive_timeout = std::chrono::seconds(3),
                         .name = "dock_client example",
                         .max_age = std::chrono::milliseconds(200), // older on arrival: not returned
                         .reconnect = true});                       // lost: connect again, with back-off
    if (auto e = client.connect(argv[1], static_cast<std::uint16_t>(port))) {
        std::fprintf(stderr, "%s\n", e->message.c_str()); // e.g. "cannot connect to ...: Connection refused"
        return 1;
    }
    if (auto e = client.subscribe({.min_interval_ms = 0, .groups = kAllGroups})) {
        std::fprintf(stderr, "%s\n", e->message.c_str());
        return 1;
    }
    for (long n = 0; count == 0 || n < count;) {
        auto event = client.receive(); // a RESULT, a HEARTBEAT, or the error that ended a session
        if (auto* m = std::get_if<ResultMessage>(&event)) {
            ++n;
            const auto& r = m->result;
            if (m->dropped > 0) std::fprintf(stderr, "%u results lost (reading too slowly)\n", m->dropped);
            const bool current =
                m->timing && (m->timing->reader_state & kStateReady) && !(m->timing->reader_state & kStateFault);
            if (!current) {
                std::printf("#%u reader not ready or faulted: stop\n", r.sequence);
            } else if (r.docking_valid) {
                std::printf("#%u '%s' dock x %.1f mm y %.1f mm theta %.2f deg, %.0f ms old\n", r.sequence,
                            r.payload.c_str(), r.dock_x_mm, r.dock_y_mm, r.dock_theta_deg, m->timing->arrival_age_ms);
            } else {
                std::printf("#%u no valid docking pose (%s)\n", r.sequence,
                            r.pattern_seen ? "pattern seen" : "no pattern");
            }
            std::fflush(stdout);
        } else if (auto* e = std::get_if<ClientError>(&event)) {
            std::fprintf(stderr, "%s: connecting again\n", e->message.c_str()); // reconnect is on
        }
    }
    return 0;
}
