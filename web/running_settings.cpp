#include "web/running_settings.hpp"

namespace fima::web {

std::map<std::string, EffectiveValue, std::less<>> effectiveValues(const std::vector<server::SettingState>& listed,
                                                                   const RunningSettings& running) {
    std::map<std::string, EffectiveValue, std::less<>> out;
    for (const server::SettingState& s : listed) {
        if (s.spec == nullptr) continue;
        const std::string& key = s.spec->key;
        const auto started = running.started.find(key);
        if (started == running.started.end() || started->second == s.value) continue;
        if (const auto o = running.overrides.find(key); o != running.overrides.end()) {
            out.emplace(key, EffectiveValue{started->second, o->second, false});
        } else if (s.spec->apply == server::SettingApply::Restart) {
            out.emplace(key, EffectiveValue{started->second, "waits for a restart", true});
        }
    }
    return out;
}

} // namespace fima::web
