#include "eval/metrics.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <numeric>

#include "core/marker/datamatrix_writer.hpp"
#include "core/marker/tag36h10.hpp"

namespace fima::eval {

void RateCell::add(const ReadOutcome& o) {
    ++images;
    if (o.found) {
        ++found;
        found_ms.push_back(o.time_ms);
    }
    if (o.wrong > 0) ++wrong_images;
    wrong += o.wrong;
}

std::optional<double> RateCell::rate() const {
    if (images == 0) return std::nullopt;
    return static_cast<double>(found) / images;
}

std::optional<double> RateCell::meanMs() const {
    if (found_ms.empty()) return std::nullopt;
    return std::accumulate(found_ms.begin(), found_ms.end(), 0.0) / static_cast<double>(found_ms.size());
}

std::optional<double> RateCell::medianMs() const {
    if (found_ms.empty()) return std::nullopt;
    std::vector<double> v = found_ms;
    const std::size_t mid = v.size() / 2;
    std::nth_element(v.begin(), v.begin() + static_cast<std::ptrdiff_t>(mid), v.end());
    if (v.size() % 2 == 1) return v[mid];
    const double upper = v[mid];
    return (upper + *std::max_element(v.begin(), v.begin() + static_cast<std::ptrdiff_t>(mid))) / 2;
}

PaperFigures paperFigures(Reader reader) {
    PaperFigures p;
    switch (reader) {
    case Reader::DahPaper:
        p.clean_rate = 0.97;
        p.occluded_rate = 0.673;
        p.note = "the paper's DAH row";
        break;
    case Reader::DahFima:
        p.note = "beyond the paper (no paper figure)";
        break;
    case Reader::Aruco:
        p.note = "not known here";
        break;
    case Reader::DataMatrix:
        p.clean_rate = 0.19;
        p.note = "the paper's text: 19% (taken as the clean column)";
        break;
    case Reader::DataMatrixBox:
        p.clean_rate = 0.84;
        p.note = "the paper's text: 84% (taken as the clean column)";
        break;
    }
    return p;
}

std::string dataCapacity(Reader reader, double size_mm, double min_module_mm) {
    char buf[160];
    switch (reader) {
    case Reader::DahPaper:
    case Reader::DahFima: {
        const auto cap = marker::dahCapacity(size_mm, min_module_mm);
        std::snprintf(buf, sizeof buf, "%d ASCII chars (%dx%d DM)", cap.ascii_chars, cap.symbol_size, cap.symbol_size);
        return buf;
    }
    case Reader::Aruco: {
        std::snprintf(buf, sizeof buf, "1 of %d ids (%.1f bits)", marker::kTag36h10Size,
                      std::log2(static_cast<double>(marker::kTag36h10Size)));
        return buf;
    }
    case Reader::DataMatrix:
    case Reader::DataMatrixBox: {
        // Bare: the symbol spans the side; boxed: 7/8 of it, with 2 modules of white to the band.
        int best = 0;
        for (int n : marker::squareDataMatrixSizes()) {
            const double module = reader == Reader::DataMatrix ? size_mm / n : 7 * size_mm / (8.0 * (n + 4));
            if (module >= min_module_mm) best = n;
        }
        if (best == 0) return "none";
        std::snprintf(buf, sizeof buf, "%d ASCII chars (%dx%d DM)", marker::dataMatrixDataCodewords(best), best, best);
        return buf;
    }
    }
    return "?";
}

GoalVerdict goalVerdict(const std::vector<Table1Row>& rows) {
    GoalVerdict v;
    const auto fima =
        std::find_if(rows.begin(), rows.end(), [](const Table1Row& r) { return r.reader == Reader::DahFima; });
    if (fima == rows.end()) return v;
    v.has_dah = true;
    v.clean = fima->clean.rate().value_or(0);
    v.occluded = fima->occluded.rate();
    v.wrong = fima->clean.wrong + fima->occluded.wrong;
    v.rates_met = v.clean >= 0.995 && v.occluded.value_or(1) >= 0.95 && v.wrong == 0;
    const auto full = [](const RateCell& c) { return c.images > 0 && c.found == c.images; };
    for (const auto& r : rows) {
        if (kindOf(r.reader) == marker::MarkerKind::Dah) continue;
        bool behind = false, tied = false;
        const auto column = [&](const RateCell& dah, const RateCell& other) {
            if (dah.rate().value_or(0) > other.rate().value_or(0)) return;
            if (full(dah) && full(other)) {
                tied = true;
            } else {
                behind = true;
            }
        };
        column(fima->clean, r.clean);
        if (fima->occluded.images > 0) column(fima->occluded, r.occluded);
        if (behind) {
            v.behind.push_back(readerTitle(r.reader));
        } else if (tied) {
            v.tied_at_full.push_back(readerTitle(r.reader));
        }
    }
    return v;
}

std::vector<Table1Row> table1(const std::vector<Sample>& samples, double size_mm) {
    std::vector<Table1Row> rows;
    for (const Reader r : kReaders) {
        Table1Row row;
        row.reader = r;
        for (const auto& s : samples) {
            if (s.reader != r) continue;
            (s.occluded ? row.occluded : row.clean).add(s.outcome);
        }
        if (row.clean.images + row.occluded.images == 0) continue;
        row.capacity = dataCapacity(r, size_mm);
        row.paper = paperFigures(r);
        rows.push_back(std::move(row));
    }
    return rows;
}

std::vector<double> evenEdges(double lo, double hi, int bins) {
    std::vector<double> e;
    for (int i = 0; i <= bins; ++i)
        e.push_back(lo + (hi - lo) * i / bins);
    return e;
}

std::vector<Bin> binRates(const std::vector<Sample>& samples, Reader reader, bool occluded, BinBy by,
                          const std::vector<double>& edges) {
    std::vector<Bin> bins;
    for (std::size_t i = 0; i + 1 < edges.size(); ++i)
        bins.push_back({edges[i], edges[i + 1], {}});
    for (const auto& s : samples) {
        if (s.reader != reader || s.occluded != occluded) continue;
        const double v = by == BinBy::Distance ? s.distance_mm : s.view_angle_deg;
        for (std::size_t i = 0; i < bins.size(); ++i) {
            const bool last = i + 1 == bins.size();
            if (v >= bins[i].lo && (v < bins[i].hi || (last && v <= bins[i].hi))) {
                bins[i].cell.add(s.outcome);
                break;
            }
        }
    }
    return bins;
}

} // namespace fima::eval
