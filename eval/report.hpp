// Table 1 and its plots as text: Markdown and CSV tables with the paper's figures beside ours (n/a
// where the paper's figure is not known), every reading as CSV, and SVG line charts of the
// detection rate against distance and against viewing angle.
// Thread-safety: pure functions; reentrant.
#pragma once

#include <string>
#include <vector>

#include "eval/metrics.hpp"

namespace fima::eval {

// "97.0%" or "n/a".
[[nodiscard]] std::string percent(const std::optional<double>& rate);

[[nodiscard]] std::string table1Markdown(const std::vector<Table1Row>& rows);
[[nodiscard]] std::string table1Csv(const std::vector<Table1Row>& rows);
[[nodiscard]] std::string samplesCsv(const std::vector<Sample>& samples);

struct Series {
    std::string name;
    bool dashed = false;
    std::vector<Bin> bins; // bins without images are left out of the line
};
// A line chart of detection rate (0-100%) over the bins' centres.
[[nodiscard]] std::string rateChartSvg(const std::string& title, const std::string& x_label,
                                       const std::vector<Series>& series);
// The two charts of Table 1: every reader, clean (solid) and occluded (dashed).
[[nodiscard]] std::string rateVsDistanceSvg(const std::vector<Sample>& samples, double lo_mm, double hi_mm);
[[nodiscard]] std::string rateVsAngleSvg(const std::vector<Sample>& samples, double max_deg);

} // namespace fima::eval

namespace fima::eval {

// A scatter plot of points (x, y) in named groups, with its axes' labels.
struct PointGroup {
    std::string name;
    std::string colour;
    std::vector<std::pair<double, double>> points;
};
// Round values for an axis from `lo` to `hi`: 1, 2, 2.5 or 5 x 10^k apart, four to nine of them
// (none for an empty or non-finite range).
[[nodiscard]] std::vector<double> niceTicks(double lo, double hi);

[[nodiscard]] std::string scatterSvg(const std::string& title, const std::string& x_label, const std::string& y_label,
                                     const std::vector<PointGroup>& groups);

// Box plots (min, quartiles, median, max) of named groups of values.
struct ValueGroup {
    std::string name;
    std::string colour;
    std::vector<double> values;
};
[[nodiscard]] std::string boxPlotSvg(const std::string& title, const std::string& y_label,
                                     const std::vector<ValueGroup>& groups);

} // namespace fima::eval
