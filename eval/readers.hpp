// How each marker of Table 1 is read (docs/evaluation.md "Readers"), and how a reading is judged
// against the image's ground truth. Every reader is FiMa's detector in the mode for that marker:
//   DAH, paper's rule   dah mode, dm+aruco only (no dmbox, no registry): the paper's reader
//   DAH, FiMa           dah mode with every read path: dmbox, and ids+registry with a registry of
//                       the dataset's payloads and ~2000 others (the plant's station list)
//   ArUco               aruco mode, tag36h10 with up to 4 corrected bits
//   Data Matrix         dm mode: ZXing-cpp's own detector on each ink-region crop, a clock-track
//                       sampled grid, then the whole frame
//   Data Matrix + box   dmbox mode: the finder box found, its modules sampled, ZXing in pure mode
// Found: the truth's payload (ArUco: its id) is among what the reader returned. Wrong: anything
// else it returned (another payload, another id): a marker not in the image never counts as found.
// Thread-safety: MarkerReaders is thread-bound (it owns detectors); judge() is reentrant.
#pragma once

#include <array>
#include <memory>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "core/detect/dah/marker_registry.hpp"
#include "core/detect/detection.hpp"
#include "core/detect/detector.hpp"
#include "eval/dataset.hpp"

namespace fima::eval {

enum class Reader { DahPaper, DahFima, Aruco, DataMatrix, DataMatrixBox };
inline constexpr std::array<Reader, 5> kReaders{Reader::DahPaper, Reader::DahFima, Reader::Aruco, Reader::DataMatrix,
                                                Reader::DataMatrixBox};
// "dah-paper", "dah-fima", "aruco", "dm", "dmbox" (CSV) and the table's wording.
[[nodiscard]] std::string readerKey(Reader r);
[[nodiscard]] std::string readerTitle(Reader r);
// The readers of a marker kind: DAH has two (the paper's rule, and FiMa's read paths).
[[nodiscard]] std::vector<Reader> readersFor(marker::MarkerKind kind);
[[nodiscard]] marker::MarkerKind kindOf(Reader r);

struct ReadOutcome {
    bool found = false;
    int wrong = 0;       // results that are not the truth
    double time_ms = 0;  // wall time of the detector's call
    std::string read_by; // DAH: the read path of the true pattern ("dm+aruco", "dmbox", "ids+registry")
};

// Judges what a reader returned for `truth`'s image (the time is left 0).
[[nodiscard]] ReadOutcome judge(Reader reader, const detect::DetectionResult& result, const ViewTruth& truth);

// The detector options of each reader (`registry` for DahFima).
[[nodiscard]] detect::DetectorOptions readerOptions(Reader reader,
                                                    std::shared_ptr<const detect::MarkerRegistry> registry);

// The registry DahFima reads with: `payloads` and random others up to `size` in all.
[[nodiscard]] Expected<std::shared_ptr<const detect::MarkerRegistry>> plantRegistry(std::vector<std::string> payloads,
                                                                                    std::size_t size = 2000);

class MarkerReaders {
  public:
    explicit MarkerReaders(const std::shared_ptr<const detect::MarkerRegistry>& registry);
    // Reads `image` with `reader`, timed, and judges it against `truth`.
    [[nodiscard]] ReadOutcome read(Reader reader, const cv::Mat& image, const ViewTruth& truth);

  private:
    std::vector<detect::Detector> detectors_; // one per kReaders entry
    detect::DetectionResult result_;
};

} // namespace fima::eval
