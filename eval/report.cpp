#include "eval/report.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <sstream>
#include <vector>

#include "core/common/xml_text.hpp"

namespace fima::eval {
namespace {

std::string fixed(const std::optional<double>& v, int decimals) {
    if (!v) return "n/a";
    char buf[64];
    std::snprintf(buf, sizeof buf, "%.*f", decimals, *v);
    return buf;
}

std::string csvRate(const std::optional<double>& v) { return v ? fixed(*v * 100, 2) : "n/a"; }

// Colours of the readers, in kReaders order.
const char* colour(Reader r) {
    switch (r) {
    case Reader::DahPaper:
        return "#1f77b4";
    case Reader::DahFima:
        return "#2ca02c";
    case Reader::Aruco:
        return "#ff7f0e";
    case Reader::DataMatrix:
        return "#d62728";
    case Reader::DataMatrixBox:
        return "#9467bd";
    }
    return "#000";
}

std::string escapeXml(const std::string& s) { return fima::xmlEscape(s); }

std::vector<Series> readerSeries(const std::vector<Sample>& samples, BinBy by, const std::vector<double>& edges) {
    std::vector<Series> out;
    for (const Reader r : kReaders) {
        for (const bool occluded : {false, true}) {
            auto bins = binRates(samples, r, occluded, by, edges);
            if (std::none_of(bins.begin(), bins.end(), [](const Bin& b) { return b.cell.images > 0; })) continue;
            out.push_back({readerTitle(r) + (occluded ? ", occluded" : ", clean"), occluded, std::move(bins)});
        }
    }
    return out;
}

} // namespace

std::string percent(const std::optional<double>& rate) { return rate ? fixed(*rate * 100, 1) + "%" : "n/a"; }

std::string table1Markdown(const std::vector<Table1Row>& rows) {
    std::ostringstream o;
    o << "| marker | data capacity (50 mm) | clean: ours | clean: paper | occluded: ours | occluded: paper | "
         "mean time clean, ms (median) | mean time occluded, ms (median) | paper's time | wrong reads |\n";
    o << "|---|---|---|---|---|---|---|---|---|---|\n";
    for (const auto& r : rows) {
        o << "| " << readerTitle(r.reader) << " | " << r.capacity << " | " << percent(r.clean.rate()) << " ("
          << r.clean.found << "/" << r.clean.images << ") | " << percent(r.paper.clean_rate) << " | "
          << percent(r.occluded.rate()) << " (" << r.occluded.found << "/" << r.occluded.images << ") | "
          << percent(r.paper.occluded_rate) << " | " << fixed(r.clean.meanMs(), 1) << " ("
          << fixed(r.clean.medianMs(), 1) << ") | " << fixed(r.occluded.meanMs(), 1) << " ("
          << fixed(r.occluded.medianMs(), 1) << ") | " << fixed(r.paper.mean_ms, 1) << " | "
          << r.clean.wrong + r.occluded.wrong << " |\n";
    }
    return o.str();
}

std::string table1Csv(const std::vector<Table1Row>& rows) {
    std::ostringstream o;
    o << "reader,capacity,clean_images,clean_found,clean_rate_pct,paper_clean_rate_pct,occluded_images,"
         "occluded_found,occluded_rate_pct,paper_occluded_rate_pct,clean_mean_ms,clean_median_ms,occluded_mean_ms,"
         "occluded_median_ms,paper_mean_ms,wrong_clean,wrong_occluded\n";
    for (const auto& r : rows) {
        o << readerKey(r.reader) << ",\"" << r.capacity << "\"," << r.clean.images << "," << r.clean.found << ","
          << csvRate(r.clean.rate()) << "," << csvRate(r.paper.clean_rate) << "," << r.occluded.images << ","
          << r.occluded.found << "," << csvRate(r.occluded.rate()) << "," << csvRate(r.paper.occluded_rate) << ","
          << fixed(r.clean.meanMs(), 3) << "," << fixed(r.clean.medianMs(), 3) << "," << fixed(r.occluded.meanMs(), 3)
          << "," << fixed(r.occluded.medianMs(), 3) << "," << fixed(r.paper.mean_ms, 3) << "," << r.clean.wrong << ","
          << r.occluded.wrong << "\n";
    }
    return o.str();
}

std::string samplesCsv(const std::vector<Sample>& samples) {
    std::ostringstream o;
    o << "file,reader,occluded,background,distance_mm,view_angle_deg,found,wrong,time_ms,read_by\n";
    for (const auto& s : samples) {
        o << s.file << "," << readerKey(s.reader) << "," << (s.occluded ? 1 : 0) << "," << backgroundName(s.background)
          << "," << fixed(s.distance_mm, 1) << "," << fixed(s.view_angle_deg, 1) << "," << (s.outcome.found ? 1 : 0)
          << "," << s.outcome.wrong << "," << fixed(s.outcome.time_ms, 3) << "," << s.outcome.read_by << "\n";
    }
    return o.str();
}

std::string rateChartSvg(const std::string& title, const std::string& x_label, const std::vector<Series>& series) {
    constexpr double kW = 820, kH = 440, kLeft = 60, kRight = 300, kTop = 40, kBottom = 60;
    const double pw = kW - kLeft - kRight, ph = kH - kTop - kBottom;
    double lo = 0, hi = 1;
    bool any = false;
    for (const auto& s : series) {
        for (const auto& b : s.bins) {
            lo = any ? std::min(lo, b.lo) : b.lo;
            hi = any ? std::max(hi, b.hi) : b.hi;
            any = true;
        }
    }
    const auto x = [&](double v) { return kLeft + pw * (v - lo) / (hi > lo ? hi - lo : 1); };
    const auto y = [&](double r) { return kTop + ph * (1 - r); };
    std::ostringstream o;
    char buf[256];
    std::snprintf(buf, sizeof buf,
                  "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"%.0f\" height=\"%.0f\" viewBox=\"0 0 %.0f %.0f\" "
                  "font-family=\"sans-serif\" font-size=\"12\">\n",
                  kW, kH, kW, kH);
    o << buf << "<rect width=\"100%\" height=\"100%\" fill=\"#fff\"/>\n";
    o << "<text x=\"" << kLeft << "\" y=\"22\" font-size=\"15\">" << escapeXml(title) << "</text>\n";
    for (int k = 0; k <= 10; ++k) { // horizontal grid every 10%
        std::snprintf(buf, sizeof buf,
                      "<line x1=\"%.1f\" y1=\"%.1f\" x2=\"%.1f\" y2=\"%.1f\" stroke=\"#ddd\"/><text x=\"%.1f\" "
                      "y=\"%.1f\" text-anchor=\"end\">%d%%</text>\n",
                      kLeft, y(k / 10.0), kLeft + pw, y(k / 10.0), kLeft - 6, y(k / 10.0) + 4, k * 10);
        o << buf;
    }
    for (int k = 0; k <= 8; ++k) {
        const double v = lo + (hi - lo) * k / 8;
        std::snprintf(buf, sizeof buf,
                      "<line x1=\"%.1f\" y1=\"%.1f\" x2=\"%.1f\" y2=\"%.1f\" stroke=\"#888\"/><text x=\"%.1f\" "
                      "y=\"%.1f\" text-anchor=\"middle\">%.0f</text>\n",
                      x(v), kTop + ph, x(v), kTop + ph + 5, x(v), kTop + ph + 18, v);
        o << buf;
    }
    std::snprintf(buf, sizeof buf,
                  "<rect x=\"%.1f\" y=\"%.1f\" width=\"%.1f\" height=\"%.1f\" fill=\"none\" stroke=\"#444\"/>\n"
                  "<text x=\"%.1f\" y=\"%.1f\" text-anchor=\"middle\">",
                  kLeft, kTop, pw, ph, kLeft + pw / 2, kH - 18);
    o << buf << escapeXml(x_label) << "</text>\n";
    std::snprintf(buf, sizeof buf,
                  "<text x=\"16\" y=\"%.1f\" transform=\"rotate(-90 16 %.1f)\" text-anchor=\"middle\">detection "
                  "rate</text>\n",
                  kTop + ph / 2, kTop + ph / 2);
    o << buf;
    for (std::size_t i = 0; i < series.size(); ++i) {
        const auto& s = series[i];
        // The colour of the reader named first in the series name.
        const char* c = "#000";
        for (const Reader r : kReaders) {
            if (s.name.rfind(readerTitle(r), 0) == 0) c = colour(r);
        }
        std::string points;
        for (const auto& b : s.bins) {
            if (b.cell.images == 0) continue;
            std::snprintf(buf, sizeof buf, "%.1f,%.1f ", x((b.lo + b.hi) / 2), y(*b.cell.rate()));
            points += buf;
        }
        o << "<polyline fill=\"none\" stroke=\"" << c << "\" stroke-width=\"2\""
          << (s.dashed ? " stroke-dasharray=\"6 4\"" : "") << " points=\"" << points << "\"/>\n";
        const double ly = kTop + 10 + 18.0 * static_cast<double>(i);
        std::snprintf(buf, sizeof buf,
                      "<line x1=\"%.1f\" y1=\"%.1f\" x2=\"%.1f\" y2=\"%.1f\" stroke=\"%s\" "
                      "stroke-width=\"2\"%s/><text x=\"%.1f\" y=\"%.1f\" font-size=\"11\">",
                      kLeft + pw + 12, ly, kLeft + pw + 36, ly, c, s.dashed ? " stroke-dasharray=\"6 4\"" : "",
                      kLeft + pw + 42, ly + 4);
        o << buf << escapeXml(s.name) << "</text>\n";
    }
    o << "</svg>\n";
    return o.str();
}

std::string rateVsDistanceSvg(const std::vector<Sample>& samples, double lo_mm, double hi_mm) {
    return rateChartSvg("Detection rate against distance", "camera to marker centre, mm",
                        readerSeries(samples, BinBy::Distance, evenEdges(lo_mm, hi_mm, 8)));
}

std::string rateVsAngleSvg(const std::vector<Sample>& samples, double max_deg) {
    return rateChartSvg("Detection rate against viewing angle",
                        "angle between the marker's normal and the line of "
                        "sight, degrees",
                        readerSeries(samples, BinBy::ViewAngle, evenEdges(0, max_deg, 9)));
}

} // namespace fima::eval

namespace fima::eval {
namespace {

struct Frame {
    double lo_x, hi_x, lo_y, hi_y;
    double left = 70, top = 40, width = 520, height = 340;
    [[nodiscard]] double x(double v) const { return left + width * (v - lo_x) / (hi_x > lo_x ? hi_x - lo_x : 1); }
    [[nodiscard]] double y(double v) const { return top + height * (1 - (v - lo_y) / (hi_y > lo_y ? hi_y - lo_y : 1)); }
};

void padRange(double& lo, double& hi) {
    if (!(hi > lo)) {
        lo -= 1;
        hi += 1;
    }
    const double m = (hi - lo) * 0.08;
    lo -= m;
    hi += m;
}

std::string svgHeader(double w, double h, const std::string& title) {
    char buf[256];
    std::snprintf(buf, sizeof buf,
                  "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"%.0f\" height=\"%.0f\" viewBox=\"0 0 %.0f %.0f\" "
                  "font-family=\"sans-serif\" font-size=\"12\">\n<rect width=\"100%%\" height=\"100%%\" "
                  "fill=\"#fff\"/>\n<text x=\"70\" y=\"22\" font-size=\"15\">",
                  w, h, w, h);
    return buf + escapeXml(title) + "</text>\n";
}

} // namespace

std::vector<double> niceTicks(double lo, double hi) {
    std::vector<double> ticks;
    if (!(std::isfinite(lo) && std::isfinite(hi) && hi > lo)) return ticks;
    const double raw = (hi - lo) / 8, magnitude = std::pow(10.0, std::floor(std::log10(raw)));
    double step = 10 * magnitude;
    for (const double m : {1.0, 2.0, 2.5, 5.0}) {
        if (raw <= m * magnitude * (1 + 1e-9)) {
            step = m * magnitude;
            break;
        }
    }
    // Past 2^53 steps from zero, whole steps are no longer distinct doubles (and the count could
    // overflow): such an axis (a value far beyond any error plotted here) gets no grid.
    if (std::max(std::abs(lo), std::abs(hi)) / step > 0x1p53) return ticks;
    const auto first = static_cast<long long>(std::ceil(lo / step - 1e-9));
    for (long long k = first; static_cast<double>(k) * step <= hi + step * 1e-9; ++k)
        ticks.push_back(static_cast<double>(k) * step);
    return ticks;
}

namespace {

std::string axes(const Frame& f, const std::string& x_label, const std::string& y_label, bool x_ticks) {
    std::ostringstream o;
    char buf[320];
    std::snprintf(buf, sizeof buf,
                  "<rect x=\"%.1f\" y=\"%.1f\" width=\"%.1f\" height=\"%.1f\" fill=\"none\" "
                  "stroke=\"#444\"/>\n",
                  f.left, f.top, f.width, f.height);
    o << buf;
    // Grid lines at round values; the zero line darker (the plots are of errors around 0).
    for (const double v : niceTicks(f.lo_y, f.hi_y)) {
        std::snprintf(buf, sizeof buf,
                      "<line x1=\"%.1f\" y1=\"%.1f\" x2=\"%.1f\" y2=\"%.1f\" stroke=\"%s\"/><text x=\"%.1f\" "
                      "y=\"%.1f\" text-anchor=\"end\">%g</text>\n",
                      f.left, f.y(v), f.left + f.width, f.y(v), v == 0 ? "#999" : "#e4e4e4", f.left - 6, f.y(v) + 4, v);
        o << buf;
    }
    if (x_ticks) {
        for (const double u : niceTicks(f.lo_x, f.hi_x)) {
            std::snprintf(buf, sizeof buf,
                          "<line x1=\"%.1f\" y1=\"%.1f\" x2=\"%.1f\" y2=\"%.1f\" stroke=\"%s\"/><text x=\"%.1f\" "
                          "y=\"%.1f\" text-anchor=\"middle\">%g</text>\n",
                          f.x(u), f.top, f.x(u), f.top + f.height, u == 0 ? "#999" : "#e4e4e4", f.x(u),
                          f.top + f.height + 16, u);
            o << buf;
        }
    }
    std::snprintf(buf, sizeof buf,
                  "<text x=\"%.1f\" y=\"%.1f\" text-anchor=\"middle\">%s</text>\n<text x=\"18\" y=\"%.1f\" "
                  "transform=\"rotate(-90 18 %.1f)\" text-anchor=\"middle\">%s</text>\n",
                  f.left + f.width / 2, f.top + f.height + 36, escapeXml(x_label).c_str(), f.top + f.height / 2,
                  f.top + f.height / 2, escapeXml(y_label).c_str());
    o << buf;
    return o.str();
}

} // namespace

std::string scatterSvg(const std::string& title, const std::string& x_label, const std::string& y_label,
                       const std::vector<PointGroup>& groups) {
    Frame f{1e300, -1e300, 1e300, -1e300};
    for (const auto& g : groups) {
        for (const auto& [x, y] : g.points) {
            f.lo_x = std::min(f.lo_x, x);
            f.hi_x = std::max(f.hi_x, x);
            f.lo_y = std::min(f.lo_y, y);
            f.hi_y = std::max(f.hi_y, y);
        }
    }
    if (f.lo_x > f.hi_x) f = {0, 1, 0, 1};
    padRange(f.lo_x, f.hi_x);
    padRange(f.lo_y, f.hi_y);
    std::ostringstream o;
    o << svgHeader(900, 440, title) << axes(f, x_label, y_label, true);
    char buf[200];
    for (std::size_t i = 0; i < groups.size(); ++i) {
        const auto& g = groups[i];
        for (const auto& [x, y] : g.points) {
            std::snprintf(buf, sizeof buf,
                          "<circle cx=\"%.1f\" cy=\"%.1f\" r=\"2.2\" fill=\"%s\" fill-opacity=\"0.6\"/>", f.x(x),
                          f.y(y), g.colour.c_str());
            o << buf;
        }
        std::snprintf(buf, sizeof buf,
                      "\n<circle cx=\"%.1f\" cy=\"%.1f\" r=\"4\" fill=\"%s\"/><text x=\"%.1f\" "
                      "y=\"%.1f\">",
                      f.left + f.width + 20, f.top + 10 + 18.0 * static_cast<double>(i), g.colour.c_str(),
                      f.left + f.width + 30, f.top + 14 + 18.0 * static_cast<double>(i));
        o << buf << escapeXml(g.name) << "</text>\n";
    }
    o << "</svg>\n";
    return o.str();
}

std::string boxPlotSvg(const std::string& title, const std::string& y_label, const std::vector<ValueGroup>& groups) {
    Frame f{0, 1, 1e300, -1e300};
    for (const auto& g : groups) {
        for (const double v : g.values) {
            f.lo_y = std::min(f.lo_y, v);
            f.hi_y = std::max(f.hi_y, v);
        }
    }
    if (f.lo_y > f.hi_y) {
        f.lo_y = 0;
        f.hi_y = 1;
    }
    padRange(f.lo_y, f.hi_y);
    f.width = std::max(300.0, 70.0 * static_cast<double>(groups.size()));
    std::ostringstream o;
    o << svgHeader(f.left + f.width + 30, 470, title) << axes(f, "", y_label, false);
    char buf[400];
    const double slot = f.width / static_cast<double>(std::max<std::size_t>(1, groups.size()));
    for (std::size_t i = 0; i < groups.size(); ++i) {
        std::vector<double> v = groups[i].values;
        if (v.empty()) continue;
        std::sort(v.begin(), v.end());
        const auto q = [&](double p) {
            const double idx = p * static_cast<double>(v.size() - 1);
            const auto lo = static_cast<std::size_t>(std::floor(idx));
            const std::size_t hi = std::min(lo + 1, v.size() - 1);
            return v[lo] + (v[hi] - v[lo]) * (idx - static_cast<double>(lo));
        };
        const double cx = f.left + slot * (static_cast<double>(i) + 0.5), half = slot * 0.28;
        const char* c = groups[i].colour.c_str();
        std::snprintf(buf, sizeof buf,
                      "<line x1=\"%.1f\" y1=\"%.1f\" x2=\"%.1f\" y2=\"%.1f\" stroke=\"%s\"/>"
                      "<rect x=\"%.1f\" y=\"%.1f\" width=\"%.1f\" height=\"%.1f\" fill=\"%s\" fill-opacity=\"0.35\" "
                      "stroke=\"%s\"/><line x1=\"%.1f\" y1=\"%.1f\" x2=\"%.1f\" y2=\"%.1f\" stroke=\"%s\" "
                      "stroke-width=\"2\"/>\n",
                      cx, f.y(v.front()), cx, f.y(v.back()), c, cx - half, f.y(q(0.75)), 2 * half,
                      std::max(0.5, f.y(q(0.25)) - f.y(q(0.75))), c, c, cx - half, f.y(q(0.5)), cx + half, f.y(q(0.5)),
                      c);
        o << buf;
        std::snprintf(buf, sizeof buf,
                      "<text x=\"%.1f\" y=\"%.1f\" text-anchor=\"end\" font-size=\"11\" transform=\"rotate(-35 %.1f "
                      "%.1f)\">",
                      cx, f.top + f.height + 14, cx, f.top + f.height + 14);
        o << buf << escapeXml(groups[i].name) << "</text>\n";
    }
    o << "</svg>\n";
    return o.str();
}

} // namespace fima::eval
