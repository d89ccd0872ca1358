#include "app/cmd_serve.hpp"

#include <spdlog/spdlog.h>
#include <unistd.h>

#include <boost/asio/io_context.hpp>
#include <boost/asio/signal_set.hpp>
#include <chrono>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <iterator>
#include <memory>
#include <vector>

#include "app/cli_support.hpp"
#include "app/reader_service.hpp"

namespace fima::app {
namespace {

// A restart asked from the web UI (POST /api/restart), under systemd: the unit's Restart=always
// starts the program again (docs/deploy.md §2.1). Not 0, so that a unit with Restart=on-failure
// restarts it too.
constexpr int kExitRestart = 3;

// Under systemd (a unit's process: INVOCATION_ID, or NOTIFY_SOCKET for Type=notify): systemd
// restarts it; otherwise the program starts itself again.
bool underSystemd() {
    const auto set = [](const char* name) {
        const char* v = std::getenv(name); // NOLINT(concurrency-mt-unsafe): the service has stopped
        return v != nullptr && *v != '\0';
    };
    return set("INVOCATION_ID") || set("NOTIFY_SOCKET");
}

// The same program with the same arguments (a terminal's `fima serve ...`, a test's), in this
// process: the same PID, the same terminal. Every descriptor but 0-2 closes at the exec (the
// listeners are closed already; nothing else may hold a port). Returns only when it failed.
void startAgain() {
    std::ifstream in("/proc/self/cmdline", std::ios::binary);
    const std::string all((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
    std::vector<std::string> words;
    for (std::size_t at = 0; at < all.size();) {
        const std::size_t end = std::min(all.find('\0', at), all.size());
        words.emplace_back(all, at, end - at);
        at = end + 1;
    }
    if (words.empty()) return spdlog::error("service: cannot restart: /proc/self/cmdline is unreadable");
    std::vector<char*> argv;
    argv.reserve(words.size() + 1);
    for (auto& w : words)
        argv.push_back(w.data());
    argv.push_back(nullptr);
    spdlog::info("service: starting again");
    spdlog::default_logger()->flush();
    ::close_range(3, ~0U, CLOSE_RANGE_CLOEXEC);
    ::execv("/proc/self/exe", argv.data());
    spdlog::error("service: cannot restart: {}", std::strerror(errno)); // NOLINT(concurrency-mt-unsafe)
}

struct ServeArgs {
    ServeOptions options;
    std::vector<std::string> cameras;
    std::string bind, recordings;
    int web_port = 0, modbus_port = 0, stream_port = 0;
    double run_for = 0;
    int status_s = 5;
    bool fast = false;
};

int runServe(ServeArgs& a) {
    ServeOptions& o = a.options;
    o.cameras = a.cameras;
    if (!a.bind.empty()) o.bind = a.bind;
    if (a.web_port > 0) o.web_port = a.web_port;
    if (a.modbus_port > 0) o.modbus_port = a.modbus_port;
    if (a.stream_port > 0) o.stream_port = a.stream_port;
    if (!a.recordings.empty()) o.recordings = a.recordings;
    if (a.run_for > 0) o.run_for_s = a.run_for;
    o.status_interval = std::chrono::seconds(a.status_s);
    o.replay_real_time = !a.fast;

    boost::asio::io_context io;
    // SIGINT and SIGTERM stop it cleanly: camera, pipeline, listeners, store, in that order. The
    // handlers are installed before anything starts: a signal that arrives while the store opens
    // or the listeners bind is held by Asio and handled as soon as the loop runs.
    boost::asio::signal_set signals(io, SIGINT, SIGTERM);
    signals.async_wait([&](const boost::system::error_code& e, int signal) {
        if (!e) spdlog::info("service: signal {}, stopping", signal);
        io.stop();
    });
    ReaderService service(io, o);
    if (auto s = service.start(); !s) {
        printError(s.error().message);
        service.stop();
        return kExitFailure;
    }
    io.run();
    service.stop();
    // The stream sessions send each subscriber what is queued for it, then ERROR ShuttingDown, and
    // close: within the drain bound (2 s) and the linger after ERROR (1 s), or this deadline; the
    // other connections get at least 300 ms to close (or until nothing is left to do).
    io.restart();
    const auto begun = std::chrono::steady_clock::now();
    const auto busy = [&] {
        const auto now = std::chrono::steady_clock::now();
        return !io.stopped() && now < begun + std::chrono::seconds(4) &&
               (service.streamSessionsAlive() > 0 || now < begun + std::chrono::milliseconds(300));
    };
    while (busy())
        io.run_for(std::chrono::milliseconds(20));
    return service.restartRequested() ? kExitRestart : kExitOk;
}

} // namespace

void addServeCommand(CLI::App& app, int& exit_code) {
    auto a = std::make_shared<ServeArgs>();
    auto* cmd = app.add_subcommand("serve", "Run the reader appliance: camera, pipeline, Modbus TCP, result stream");
    cmd->footer("Without options: the simulated IR camera, store ./fima.db, Modbus 127.0.0.1:1502, stream "
                "127.0.0.1:5020.\n"
                "Options override the stored settings for this run only. Exit codes: 0 stopped by a signal or "
                "--run-for; 1 could not start (store, port, address); 3 a restart asked from the web UI, under systemd "
                "(which starts it again; outside systemd the program starts itself again).");
    cmd->add_option("--db", a->options.db, "SQLite store (created if missing)")->capture_default_str();
    cmd->add_option("--camera", a->cameras,
                    "[NAME=]SPEC, SPEC: sim, a V4L2 device (/dev/video0, /dev/v4l/by-path/...), or a replay "
                    "folder or video file; repeated for several cameras (at most 4), numbered 1.. in order")
        ->allow_extra_args(false);
    cmd->add_option("--bind", a->bind, "address of every listener (e.g. 0.0.0.0)");
    cmd->add_option("--web-port", a->web_port, "web UI port")->check(CLI::Range(1, 65535));
    cmd->add_flag("--https", a->options.https,
                  "serve the web UI over HTTPS (as the setting web.https; the self-signed certificate unless "
                  "web.tls_certificate names the plant's)");
    cmd->add_option("--mqtt", a->options.mqtt,
                    "publish to this MQTT broker for this run, mqtt://HOST[:PORT] or mqtts://HOST[:PORT] (as the "
                    "setting mqtt.broker; Sparkplug B unless mqtt.mode says json)");
    cmd->add_option("--modbus-port", a->modbus_port, "Modbus TCP port")->check(CLI::Range(1, 65535));
    cmd->add_option("--stream-port", a->stream_port, "result stream port")->check(CLI::Range(1, 65535));
    cmd->add_option("--workers", a->options.workers, "detection workers (0: one per core)")->check(CLI::Range(0, 64));
    cmd->add_option("--record-dir", a->recordings,
                    "keep the last frames and save them here when reading stops, and the no-read image buffer's frames "
                    "in DIR/no-reads");
    cmd->add_option("--run-for", a->run_for, "stop after this many seconds")->check(CLI::Range(0.0, 1e7));
    cmd->add_option("--status-interval", a->status_s, "seconds between status lines")->check(CLI::Range(1, 3600));
    cmd->add_flag("--as-fast-as-possible", a->fast, "replay without real-time pacing");
    cmd->add_flag("--exit-at-end", a->options.exit_at_end, "stop when a replay ends");
    cmd->add_flag("--loop", a->options.replay_loop, "start a replay again at its end");
    cmd->add_option("--replay-cache-mb", a->options.replay_cache_mb,
                    "keep each replay's decoded frames, up to this many MB, for its later passes (demos, "
                    "benchmarks: a file removed meanwhile is not noticed)")
        ->check(CLI::Range(0, 4096));
    cmd->add_flag("--read-only-store", a->options.read_only_store,
                  "open the store read-only (a read-only file or medium): settings cannot change, no event or "
                  "counter is kept, web logins last until the reader stops");
    cmd->callback([a, &exit_code] {
        exit_code = runServe(*a);
        // The service is gone (its listeners, store and threads): start again, or let systemd.
        if (exit_code == kExitRestart && !underSystemd()) startAgain();
    });
}

} // namespace fima::app
