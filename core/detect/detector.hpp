// The DAH detector: one straight sequence of stages (preprocess -> contours -> filter -> refine
// -> warp + decode -> combine), each timed, each a function that a test can call alone: in
// candidates.hpp, contours.hpp and canonical.hpp (shared), aruco/, datamatrix/ and dah/
// (core/README.md).
#pragma once

#include <memory>
#include <string>
#include <utility>
#include <vector>

#include <opencv2/core.hpp>

#include "core/detect/detection.hpp"
#include "core/detect/detector_options.hpp"

namespace fima::detect {

// Images of the stages, filled when asked for (for `fima detect --debug-dir`).
struct DebugImages {
    std::vector<std::pair<std::string, cv::Mat>> images; // name (file stem), BGR or grey image
};

struct DetectorWorkspace;

// A detector with its own buffers (pyramid, binaries, contour trees, candidate lists, canonical
// views, module grids, a cache of decoded Data Matrix grids), kept from frame to frame: reading
// frames of one size into the same DetectionResult allocates nothing once the buffers have grown
// (after a frame or two), as long as no Data Matrix grid new to the cache must go to ZXing. dm
// mode (bare symbols, ZXing's own detector on crops) and the debug images still allocate.
// Thread-safety: thread-bound. A Detector may move between threads but is used by one at a time;
// run one per thread (they share nothing but the read-only dictionary).
class Detector {
  public:
    explicit Detector(DetectorOptions options = {});
    ~Detector();
    Detector(Detector&&) noexcept;
    Detector& operator=(Detector&&) noexcept;
    Detector(const Detector&) = delete;
    Detector& operator=(const Detector&) = delete;

    [[nodiscard]] const DetectorOptions& options() const { return options_; }
    // A new marker registry (the plant's list changed) from the next frame on; null turns the
    // ids+registry read off. Costs a reference count, allocates nothing else.
    void setRegistry(std::shared_ptr<const MarkerRegistry> registry) { options_.registry = std::move(registry); }

    // Detects in a grayscale frame (CV_8UC1; anything else gives an empty result) into `result`,
    // whose vectors and strings are reused: pass the same one every frame.
    void detect(const cv::Mat& gray, DetectionResult& result, DebugImages* debug = nullptr);

  private:
    DetectorOptions options_;
    std::unique_ptr<DetectorWorkspace> ws_;
};

// One frame with a Detector of its own (allocates its buffers on every call).
// Thread-safety: reentrant.
[[nodiscard]] DetectionResult detect(const cv::Mat& gray, const DetectorOptions& options = {},
                                     DebugImages* debug = nullptr);

} // namespace fima::detect
