#include "web/read_rate.hpp"

#include <cmath>

namespace fima::web {
namespace {

std::string percent(double rate) { return std::to_string(static_cast<int>(std::lround(rate * 100))) + "%"; }

// A value as the banner says it: strings bare, the rest as JSON.
std::string shown(const nlohmann::json& v) { return v.is_string() ? v.get<std::string>() : v.dump(); }

} // namespace

std::optional<ReadRateDrop> readRateFell(const ReadCounts& before, const ReadCounts& after, const ReadRateRule& rule) {
    if (before.frames() < rule.min_frames || after.frames() < rule.min_frames) return std::nullopt;
    const double b = before.rate();
    const double a = after.rate();
    if (b - a < rule.min_drop) return std::nullopt;
    return ReadRateDrop{b, a};
}

std::string readRateText(const ReadRateDrop& drop, const server::SettingMap& changed) {
    std::string what;
    for (const auto& [key, value] : changed)
        what += (what.empty() ? "" : ", ") + key + " " + shown(value);
    return "read rate fell from " + percent(drop.before) + " to " + percent(drop.after) +
           (what.empty() ? std::string() : " after " + what);
}

void ReadRateHistory::add(RateClock::time_point at, const ReadCounts& cumulative) {
    if (!samples_.empty() &&
        (cumulative.reads < samples_.back().counts.reads || cumulative.no_reads < samples_.back().counts.no_reads))
        samples_.clear();
    samples_.push_back({at, cumulative});
    while (samples_.size() > 2 && samples_.front().at < at - keep_)
        samples_.pop_front();
}

std::optional<ReadCounts> ReadRateHistory::between(RateClock::time_point from, RateClock::time_point to) const {
    if (samples_.empty()) return std::nullopt;
    // The last sample at or before t; the first one when all are later.
    const auto at = [&](RateClock::time_point t) {
        const Sample* best = &samples_.front();
        for (const Sample& s : samples_)
            if (s.at <= t) best = &s;
        return best;
    };
    const Sample* a = at(from);
    const Sample* b = at(to);
    if (a == b || b->at < a->at) return std::nullopt;
    return ReadCounts{b->counts.reads - a->counts.reads, b->counts.no_reads - a->counts.no_reads};
}

std::optional<RateClock::time_point> ReadRateHistory::oldest() const {
    if (samples_.empty()) return std::nullopt;
    return samples_.front().at;
}

nlohmann::json toJson(const ReadRateWarning& w) {
    return {{"camera", w.camera},
            {"time_ms", w.time_ms},
            {"before_percent", std::lround(w.drop.before * 100)},
            {"after_percent", std::lround(w.drop.after * 100)},
            {"changed", w.changed},
            {"previous", w.previous},
            {"text", w.text}};
}

ReadRateWatch::ReadRateWatch(int cameras, std::chrono::seconds window, ReadRateRule rule)
    : window_(window), rule_(rule), cameras_(static_cast<std::size_t>(cameras < 1 ? 1 : cameras),
                                             PerCamera{ReadRateHistory(window * 4), std::nullopt, std::nullopt}) {}

void ReadRateWatch::sample(int camera, RateClock::time_point at, const ReadCounts& cumulative) {
    const std::lock_guard lock(mutex_);
    if (camera < 1 || static_cast<std::size_t>(camera) > cameras_.size()) return;
    cameras_[static_cast<std::size_t>(camera - 1)].history.add(at, cumulative);
}

void ReadRateWatch::changed(int camera, RateClock::time_point at, const server::SettingMap& previous,
                            const server::SettingMap& changed) {
    const std::lock_guard lock(mutex_);
    if (camera < 1 || static_cast<std::size_t>(camera) > cameras_.size()) return;
    PerCamera& c = cameras_[static_cast<std::size_t>(camera - 1)];
    // A second change within the window after the first is compared with the rate before the
    // first: the engineer's "before" is how it read before they began.
    if (c.watched && at < c.watched->last + window_) {
        for (const auto& [key, value] : changed)
            c.watched->changed[key] = value;
        for (const auto& [key, value] : previous)
            c.watched->previous.emplace(key, value); // the first change's previous value stays
        c.watched->last = at;
    } else {
        c.watched = Watched{at, at, previous, changed};
    }
    c.warning.reset();
}

std::vector<ReadRateWarning> ReadRateWatch::poll(RateClock::time_point now, std::int64_t wall_ms) {
    const std::lock_guard lock(mutex_);
    std::vector<ReadRateWarning> raised;
    for (std::size_t i = 0; i < cameras_.size(); ++i) {
        PerCamera& c = cameras_[i];
        if (!c.watched || now < c.watched->last + window_) continue;
        const Watched w = std::move(*c.watched);
        c.watched.reset();
        const auto before = c.history.between(w.first - window_, w.first);
        const auto after = c.history.between(w.last, now);
        if (!before || !after) continue;
        const auto drop = readRateFell(*before, *after, rule_);
        if (!drop) continue;
        ReadRateWarning warning{static_cast<int>(i + 1),       wall_ms, *drop, w.changed, w.previous,
                                readRateText(*drop, w.changed)};
        c.warning = warning;
        raised.push_back(std::move(warning));
    }
    return raised;
}

std::vector<ReadRateWarning> ReadRateWatch::warnings() const {
    const std::lock_guard lock(mutex_);
    std::vector<ReadRateWarning> out;
    for (const PerCamera& c : cameras_)
        if (c.warning) out.push_back(*c.warning);
    return out;
}

server::SettingMap cameraKeys(const server::SettingMap& values) {
    server::SettingMap out;
    for (const auto& [key, value] : values)
        if (key.starts_with("camera.") && key != server::setting::kCameraDevice.name) out.emplace(key, value);
    return out;
}

} // namespace fima::web
