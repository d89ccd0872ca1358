// The settings as the running service uses them, against the stored ones (docs/http-api.md
// "Settings"): a "restart" setting stored since the service started waits for a restart (it is
// pending); one the command line overrides keeps the command line's value whatever is stored
// (`--web-port 28080` while web.port says 8080). The service says what it started with and what
// its command line overrides (RunningSettings); effectiveValues compares, without HTTP.
// Thread-safety: values and reentrant functions; the hooks are the service's (thread-safe).
#pragma once

#include <functional>
#include <map>
#include <optional>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "server/store/settings.hpp"
#include "server/store/store.hpp"

namespace fima::web {

struct RunningSettings {
    // Each key's value in effect when the service started (the store's, or the command line's),
    // for one camera; a key missing is taken as in effect as stored.
    server::SettingMap started;
    // The keys the command line sets, each with why in words: "--web-port 28080 on the command line".
    std::map<std::string, std::string, std::less<>> overrides;
};

// The service's side of the settings (WebBackend::service_settings), each hook thread-safe and
// quick, each may be empty (a test's server, a reader without them: no effective values, no restart).
struct ServiceSettingsHooks {
    // What camera `camera` (1..N) runs with; none when the service cannot say.
    std::function<std::optional<RunningSettings>(int camera)> running;
    // Stops the service cleanly, after the answer is sent, and starts it again (docs/deploy.md
    // "Restart from the web UI").
    std::function<void()> restart;
    // Camera `camera`'s camera.* settings were stored: from `previous` to `changed` (the read-rate
    // watch, web/read_rate.hpp).
    std::function<void(int camera, const server::SettingMap& previous, const server::SettingMap& changed)>
        watch_read_rate;
    // The read-rate warnings standing (web/read_rate.hpp toJson each).
    std::function<nlohmann::json()> read_rate_warnings;
};

// A setting whose value in effect differs from the stored one.
struct EffectiveValue {
    nlohmann::json value; // what the service uses
    std::string why;      // "--web-port 28080 on the command line", "waits for a restart"
    bool pending = false; // a restart applies the stored value
};

// For each listed setting whose value in effect differs from its stored `value`: the command
// line's (an override, which a restart keeps), or the value the service started with for a
// "restart" setting stored since (pending). "live" settings are in effect as stored.
[[nodiscard]] std::map<std::string, EffectiveValue, std::less<>>
effectiveValues(const std::vector<server::SettingState>& listed, const RunningSettings& running);

} // namespace fima::web
