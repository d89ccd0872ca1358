// Table 1's figures from the readings of every image: detection rate, wrong reads and the time of
// successful detections, per reader, clean and occluded; the same in bins of distance and of
// viewing angle for the plots; and the paper's own figures beside ours.
// Thread-safety: pure functions over value types; reentrant.
#pragma once

#include <optional>
#include <string>
#include <vector>

#include "eval/readers.hpp"

namespace fima::eval {

// One reading of one image.
struct Sample {
    Reader reader = Reader::DahPaper;
    bool occluded = false;
    sim::Background background = sim::Background::Plain;
    double distance_mm = 0;
    double view_angle_deg = 0;
    std::string file;
    ReadOutcome outcome;
};

struct RateCell {
    int images = 0;
    int found = 0;
    int wrong_images = 0;         // images with at least one wrong result
    int wrong = 0;                // wrong results in all
    std::vector<double> found_ms; // time of each successful detection

    void add(const ReadOutcome& o);
    [[nodiscard]] std::optional<double> rate() const;     // found / images; none without images
    [[nodiscard]] std::optional<double> meanMs() const;   // of successful detections
    [[nodiscard]] std::optional<double> medianMs() const; // of successful detections
};

// The paper's Table 1 (Bian et al. 2023) as far as it is known here; none where it is not.
struct PaperFigures {
    std::optional<double> clean_rate;
    std::optional<double> occluded_rate;
    std::optional<double> mean_ms;
    std::string note;
};
[[nodiscard]] PaperFigures paperFigures(Reader reader);

// What a 50 mm marker of each kind can carry with modules of at least `min_module_mm`.
[[nodiscard]] std::string dataCapacity(Reader reader, double size_mm, double min_module_mm = 0.9);

struct Table1Row {
    Reader reader = Reader::DahPaper;
    std::string capacity;
    RateCell clean;
    RateCell occluded;
    PaperFigures paper;
};
// One row per reader that has samples, in kReaders order.
[[nodiscard]] std::vector<Table1Row> table1(const std::vector<Sample>& samples, double size_mm);

// The evaluation's goal for the reader FiMa ships (DAH, every read path): >= 99.5% clean and
// >= 95% occluded, no wrong payload, and ahead of every other marker in both columns. Where
// another marker also reads every image of a column, no reader can be ahead of it: that column is
// a tie at 100%, reported apart from being behind.
struct GoalVerdict {
    bool has_dah = false;
    double clean = 0;
    std::optional<double> occluded; // none without occluded images
    int wrong = 0;
    bool rates_met = false;                // the two rates and no wrong payload
    std::vector<std::string> behind;       // markers the DAH does not lead in some column
    std::vector<std::string> tied_at_full; // markers it leads except for a column both read in full
    [[nodiscard]] bool met() const { return rates_met && behind.empty() && tied_at_full.empty(); }
};
[[nodiscard]] GoalVerdict goalVerdict(const std::vector<Table1Row>& rows);

enum class BinBy { Distance, ViewAngle };
struct Bin {
    double lo = 0;
    double hi = 0;
    RateCell cell;
};
// Samples of `reader` (clean or occluded) in bins [edges[i], edges[i+1]); the last bin holds its
// upper edge too. Samples outside every bin are left out.
[[nodiscard]] std::vector<Bin> binRates(const std::vector<Sample>& samples, Reader reader, bool occluded, BinBy by,
                                        const std::vector<double>& edges);
// Evenly spaced edges from lo to hi, `bins` bins.
[[nodiscard]] std::vector<double> evenEdges(double lo, double hi, int bins);

} // namespace fima::eval
