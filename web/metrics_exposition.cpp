#include "web/metrics_exposition.hpp"

#include <algorithm>
#include <array>
#include <charconv>
#include <cmath>

namespace fima::web {
namespace {

bool endsWith(std::string_view s, std::string_view suffix) {
    return s.size() >= suffix.size() && s.substr(s.size() - suffix.size()) == suffix;
}

bool isNameStart(char c) { return (c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z') || c == '_'; }
bool isDigit(char c) { return c >= '0' && c <= '9'; }

std::string_view typeName(MetricType t) {
    switch (t) {
    case MetricType::Counter:
        return "counter";
    case MetricType::Histogram:
        return "histogram";
    case MetricType::Gauge:
        break;
    }
    return "gauge";
}

// The labels as one key whatever their order: "a\0x\0b\0y\0" sorted by name.
std::string canonicalLabels(const MetricLabels& labels) {
    std::vector<const std::pair<std::string, std::string>*> sorted;
    sorted.reserve(labels.size());
    for (const auto& l : labels)
        sorted.push_back(&l);
    std::sort(sorted.begin(), sorted.end(), [](const auto* a, const auto* b) { return a->first < b->first; });
    std::string key;
    for (const auto* l : sorted) {
        key += l->first;
        key += '\0';
        key += l->second;
        key += '\0';
    }
    return key;
}

// A name clashing with the series a histogram's or a counter's family writes.
std::string nameProblem(std::string_view name, MetricType type) {
    if (!isValidMetricName(name)) return "is not a valid metric name ([a-zA-Z_:][a-zA-Z0-9_:]*)";
    if (type == MetricType::Counter && !endsWith(name, "_total")) return "is a counter: its name must end in _total";
    if (type != MetricType::Counter && endsWith(name, "_total")) return "ends in _total but is not a counter";
    for (const std::string_view reserved : {"_bucket", "_sum", "_count"})
        if (endsWith(name, reserved)) return "ends in " + std::string(reserved) + ", a histogram's series suffix";
    return {};
}

} // namespace

std::uint64_t HistogramSnapshot::count() const {
    std::uint64_t n = 0;
    for (const auto c : counts)
        n += c;
    return n;
}

Histogram::Histogram(const std::vector<double>& bounds) {
    for (const double b : bounds)
        if (std::isfinite(b) && (state_.bounds.empty() || b > state_.bounds.back())) state_.bounds.push_back(b);
    state_.counts.assign(state_.bounds.size() + 1, 0);
}

void Histogram::observe(double value) {
    if (std::isnan(value)) return;
    // Bucket i takes (bounds[i-1], bounds[i]]: the first bound not below the value.
    const auto i = static_cast<std::size_t>(std::lower_bound(state_.bounds.begin(), state_.bounds.end(), value) -
                                            state_.bounds.begin());
    const std::lock_guard lock(mutex_);
    ++state_.counts[i];
    state_.sum += value;
}

HistogramSnapshot Histogram::snapshot() const {
    const std::lock_guard lock(mutex_);
    return state_;
}

bool isValidMetricName(std::string_view name) {
    if (name.empty() || !(isNameStart(name.front()) || name.front() == ':')) return false;
    return std::all_of(name.begin(), name.end(), [](char c) { return isNameStart(c) || isDigit(c) || c == ':'; });
}

bool isValidLabelName(std::string_view name) {
    if (name.empty() || !isNameStart(name.front()) || name.starts_with("__")) return false;
    return std::all_of(name.begin(), name.end(), [](char c) { return isNameStart(c) || isDigit(c); });
}

std::string escapeLabelValue(std::string_view value) {
    std::string out;
    out.reserve(value.size());
    for (const char c : value) {
        if (c == '\\') {
            out += "\\\\";
        } else if (c == '"') {
            out += "\\\"";
        } else if (c == '\n') {
            out += "\\n";
        } else {
            out += c;
        }
    }
    return out;
}

std::string escapeHelp(std::string_view text) {
    std::string out;
    out.reserve(text.size());
    for (const char c : text) {
        if (c == '\\') {
            out += "\\\\";
        } else if (c == '\n') {
            out += "\\n";
        } else {
            out += c;
        }
    }
    return out;
}

std::string formatMetricValue(double value) {
    if (std::isnan(value)) return "NaN";
    if (std::isinf(value)) return value > 0 ? "+Inf" : "-Inf";
    std::array<char, 32> buf{};
    const auto [end, ec] = std::to_chars(buf.data(), buf.data() + buf.size(), value);
    if (ec != std::errc()) return "NaN"; // cannot happen: 32 bytes hold any double's shortest form
    return {buf.data(), end};
}

void MetricsWriter::fail(std::string why) {
    if (error_.empty()) error_ = std::move(why);
}

void MetricsWriter::family(std::string_view name, MetricType type, std::string_view help) {
    if (const std::string problem = nameProblem(name, type); !problem.empty()) {
        fail("metric '" + std::string(name.substr(0, 128)) + "' " + problem);
        return;
    }
    if (!families_.emplace(name).second) {
        fail("metric family '" + std::string(name) + "' written twice");
        return;
    }
    family_ = std::string(name);
    type_ = type;
    series_.clear();
    out_ += "# HELP ";
    out_ += name;
    out_ += ' ';
    out_ += escapeHelp(help);
    out_ += "\n# TYPE ";
    out_ += name;
    out_ += ' ';
    out_ += typeName(type);
    out_ += '\n';
}

bool MetricsWriter::admitSample(const MetricLabels& labels, MetricType as) {
    if (!error_.empty()) return false;
    if (family_.empty()) {
        fail("a sample before any metric family");
        return false;
    }
    const std::string where = "metric '" + family_ + "': ";
    if ((as == MetricType::Histogram) != (type_ == MetricType::Histogram)) {
        fail(where + (as == MetricType::Histogram ? "a histogram's samples in a " + std::string(typeName(type_))
                                                  : std::string("a single sample in a histogram")));
        return false;
    }
    std::set<std::string_view> names;
    for (const auto& [name, value] : labels) {
        if (!isValidLabelName(name)) {
            fail(where + "label name '" + name.substr(0, 64) + "' is not valid ([a-zA-Z_][a-zA-Z0-9_]*, no __ prefix)");
            return false;
        }
        if (type_ == MetricType::Histogram && name == "le") {
            fail(where + "a histogram's labels cannot include le");
            return false;
        }
        if (!names.insert(name).second) {
            fail(where + "label '" + name + "' given twice");
            return false;
        }
        if (value.size() > kMaxLabelValueBytes) {
            fail(where + "label '" + name + "' longer than " + std::to_string(kMaxLabelValueBytes) + " bytes");
            return false;
        }
    }
    if (series_.size() >= kMaxSeriesPerFamily) {
        fail(where + "more than " + std::to_string(kMaxSeriesPerFamily) + " series (labels of unbounded cardinality?)");
        return false;
    }
    if (!series_.insert(canonicalLabels(labels)).second) {
        fail(where + "two samples with the same labels");
        return false;
    }
    return true;
}

void MetricsWriter::writeSeries(std::string_view suffix, const MetricLabels& labels, const std::string* le,
                                std::string_view value) {
    out_ += family_;
    out_ += suffix;
    if (!labels.empty() || le != nullptr) {
        out_ += '{';
        bool first = true;
        for (const auto& [name, v] : labels) {
            if (!first) out_ += ',';
            first = false;
            out_ += name;
            out_ += "=\"";
            out_ += escapeLabelValue(v);
            out_ += '"';
        }
        if (le != nullptr) {
            if (!first) out_ += ',';
            out_ += "le=\"";
            out_ += *le;
            out_ += '"';
        }
        out_ += '}';
    }
    out_ += ' ';
    out_ += value;
    out_ += '\n';
}

void MetricsWriter::sample(const MetricLabels& labels, double value) {
    if (!admitSample(labels, MetricType::Gauge)) return;
    if (type_ == MetricType::Counter && !(value >= 0)) {
        fail("metric '" + family_ + "': a counter of " + formatMetricValue(value));
        return;
    }
    writeSeries("", labels, nullptr, formatMetricValue(value));
}

void MetricsWriter::sample(const MetricLabels& labels, std::uint64_t value) {
    if (!admitSample(labels, MetricType::Gauge)) return;
    writeSeries("", labels, nullptr, std::to_string(value));
}

void MetricsWriter::histogram(const MetricLabels& labels, const HistogramSnapshot& h) {
    if (!admitSample(labels, MetricType::Histogram)) return;
    if (h.counts.size() != h.bounds.size() + 1) {
        fail("metric '" + family_ + "': " + std::to_string(h.counts.size()) + " bucket counts for " +
             std::to_string(h.bounds.size()) + " bounds (one more expected: +Inf)");
        return;
    }
    for (std::size_t i = 0; i < h.bounds.size(); ++i) {
        if (!std::isfinite(h.bounds[i]) || (i > 0 && !(h.bounds[i] > h.bounds[i - 1]))) {
            fail("metric '" + family_ + "': bucket bounds must be finite and strictly increasing");
            return;
        }
    }
    std::uint64_t cumulative = 0;
    for (std::size_t i = 0; i < h.bounds.size(); ++i) {
        cumulative += h.counts[i];
        const std::string le = formatMetricValue(h.bounds[i]);
        writeSeries("_bucket", labels, &le, std::to_string(cumulative));
    }
    cumulative += h.counts.back();
    const std::string inf = "+Inf";
    writeSeries("_bucket", labels, &inf, std::to_string(cumulative));
    writeSeries("_sum", labels, nullptr, formatMetricValue(h.sum));
    writeSeries("_count", labels, nullptr, std::to_string(cumulative));
}

Expected<std::string> MetricsWriter::finish() {
    if (!error_.empty()) return invalidArgument(error_);
    return std::move(out_);
}

} // namespace fima::web
