// The Prometheus text exposition format, version 0.0.4 (prometheus.io/docs/instrumenting/
// exposition_formats): a writer of metric families (counters, gauges, histograms), each with its
// HELP and TYPE lines and its samples, and a thread-safe histogram to accumulate observations.
// Debian packages no C++ Prometheus client; this is the small part of one a reader needs.
//
// The writer holds the conventions (prometheus.io/docs/practices/naming) so that a caller cannot
// break them by accident: names match [a-zA-Z_:][a-zA-Z0-9_:]*, label names [a-zA-Z_][a-zA-Z0-9_]*
// and do not begin with "__"; a counter's name ends in "_total", a gauge's and a histogram's do not
// (nor in "_bucket", "_sum", "_count"); a family is written once, all its samples together; no
// two samples of a family have the same labels (in any order); a histogram's labels do not include
// "le"; a counter is never negative or NaN; label values are escaped (backslash, double quote,
// newline) and at most kMaxLabelValueBytes long; a family has at most kMaxSeriesPerFamily samples
// (labels must have bounded cardinality). The first rule broken is finish()'s error, naming it;
// nothing is written then (a half exposition would be a lie).
// Thread-safety: MetricsWriter is thread-bound (one per rendering); the free functions are
// reentrant; Histogram is thread-safe (one mutex: observe() from one thread, snapshot() from
// another).
#pragma once

#include <cstddef>
#include <cstdint>
#include <mutex>
#include <set>
#include <string>
#include <string_view>
#include <utility>
#include <vector>

#include "core/common/expected.hpp"

namespace fima::web {

// "text/plain; version=0.0.4; charset=utf-8": what Prometheus expects of the text format.
inline constexpr std::string_view kMetricsContentType = "text/plain; version=0.0.4; charset=utf-8";
inline constexpr std::size_t kMaxLabelValueBytes = 256;
inline constexpr std::size_t kMaxSeriesPerFamily = 1000;

enum class MetricType { Counter, Gauge, Histogram };

// A sample's labels: (name, value) pairs, in the order they are written.
using MetricLabels = std::vector<std::pair<std::string, std::string>>;

// A histogram's state: `counts[i]` the observations in (bounds[i-1], bounds[i]], the last one
// those above every bound (so counts.size() == bounds.size() + 1), and their sum.
struct HistogramSnapshot {
    std::vector<double> bounds; // upper bounds, finite, strictly increasing
    std::vector<std::uint64_t> counts;
    double sum = 0;
    [[nodiscard]] std::uint64_t count() const;
};

// Observations into fixed buckets (the bounds in the unit observed: seconds for a latency).
class Histogram {
  public:
    // `bounds` finite and strictly increasing (a bound out of order or repeated is dropped).
    explicit Histogram(const std::vector<double>& bounds);
    void observe(double value); // NaN is ignored; anything above the last bound goes to +Inf
    [[nodiscard]] HistogramSnapshot snapshot() const;

  private:
    mutable std::mutex mutex_; // guards state_
    HistogramSnapshot state_;
};

class MetricsWriter {
  public:
    // Starts the family `name`: its HELP (escaped) and TYPE lines. Samples that follow are its own.
    void family(std::string_view name, MetricType type, std::string_view help);
    // A counter's or gauge's sample of the current family.
    void sample(const MetricLabels& labels, double value);
    void sample(const MetricLabels& labels, std::uint64_t value);
    // A histogram's samples of the current family: the cumulative _bucket lines (le="..." after
    // the labels, the last le="+Inf"), _sum and _count.
    void histogram(const MetricLabels& labels, const HistogramSnapshot& h);
    // The exposition, or the first rule broken (an invalid argument naming the family and why).
    [[nodiscard]] Expected<std::string> finish();

  private:
    void fail(std::string why);
    [[nodiscard]] bool admitSample(const MetricLabels& labels, MetricType as);
    void writeSeries(std::string_view suffix, const MetricLabels& labels, const std::string* le,
                     std::string_view value);

    std::string out_;
    std::string error_;
    std::string family_; // the current family's name; empty: none yet
    MetricType type_ = MetricType::Gauge;
    std::set<std::string, std::less<>> families_;
    std::set<std::string, std::less<>> series_; // the current family's label sets, canonical
};

// The rules above, each alone (tests, and callers building a name).
[[nodiscard]] bool isValidMetricName(std::string_view name);
[[nodiscard]] bool isValidLabelName(std::string_view name);
// A label value in the text format: \ as \\, " as \", a newline as \n.
[[nodiscard]] std::string escapeLabelValue(std::string_view value);
// A HELP text: \ as \\, a newline as \n.
[[nodiscard]] std::string escapeHelp(std::string_view text);
// A sample value as Go's ParseFloat reads it: the shortest decimal that reads back the same
// double, "+Inf", "-Inf", "NaN".
[[nodiscard]] std::string formatMetricValue(double value);

} // namespace fima::web
