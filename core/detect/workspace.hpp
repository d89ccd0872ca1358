// The detector's buffers, kept from one frame to the next by fima::detect::Detector so that a
// frame like the last one is read without heap allocation: once every buffer has grown to what
// the scene needs, each stage writes into existing capacity (cv::Mat::create and
// std::vector::resize/clear do not allocate then). Internal to core/detect.
// Thread-safety: thread-bound (one workspace per Detector, one Detector per thread).
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "core/detect/candidates.hpp"
#include "core/detect/contours.hpp"
#include "core/detect/datamatrix/dm_joint.hpp"
#include "core/detect/decode_scratch.hpp"
#include "core/detect/detection.hpp"
#include "core/geometry/polygon.hpp"

namespace fima::detect {

// Stage 1: the adaptive threshold's running column sums and row prefix sums.
struct ThresholdScratch {
    std::vector<std::uint16_t> column_sums16, next_column_sums16; // windows up to 257 rows
    std::vector<int> column_sums, next_column_sums;               // wider ones
    std::vector<int> row_prefix, next_row_prefix;                 // the second row of each pair
};

// Stage 2: one contour's polygon work, and the filter's lists.
struct QuadScratch {
    std::vector<cv::Point> poly, hull, reduced;
    std::vector<cv::Vec2i> stack;
    geometry::HullScratch hull_scratch;
    std::vector<std::pair<double, std::size_t>> edges;
};
struct LevelQuad {
    Quad quad;
    int level = 0;
    bool ink = false; // outer boundary of a dark region (not a hole)
    int contour = 0;
    int parent = -1;
};
struct ClassifiedQuad {
    Quad quad;
    int level = 0;
    bool dm = false;
};
struct FilterScratch {
    QuadScratch quad;
    std::vector<LevelQuad> quads;
    std::vector<ClassifiedQuad> found;
};

// Corner refinement: the edge points of one side and one profile across it.
struct RefineScratch {
    std::vector<cv::Point2f> points;
    std::vector<float> profile;
    std::vector<float> weights; // the Huber line fit's
};

// Stage 5: which detections are bound, and pattern records kept for their strings' capacity.
struct CombinerScratch {
    std::vector<char> dm_used, aruco_used;
    std::vector<PatternDetection> pool;
    std::vector<DataMatrixDetection> spare_dms; // taken from patterns that no longer hold them
};

struct DetectorWorkspace {
    std::vector<int> levels;
    ImagePyramid pyramid;
    std::vector<cv::Mat> binaries;
    ThresholdScratch threshold;
    std::vector<ContourTree> trees;
    FilterScratch filter;
    Candidates candidates;
    RefineScratch refine;
    std::vector<std::size_t> dm_order; // the DM regions in the order they are decoded
    DecodeScratch decode;
    DataMatrixDetection dm;                   // the latest decoded Data Matrix, before it is appended
    std::vector<DataMatrixDetection> dm_pool; // records of earlier frames, for their strings
    CombinerScratch combiner;
    std::vector<Quad> bare_outlines;        // dm mode: blobs of ink tried as bare symbols
    std::vector<FailedBox> failed_boxes;    // finder boxes whose symbol did not decode alone; the first
    std::size_t failed_count = 0;           // failed_count are this frame's
    std::vector<DataMatrixDetection> joint; // what the joint read made of them
    // Where the guided and the merged-outline searches decoded this frame (the predicted cells,
    // before refinement), for the debug images.
    std::vector<Quad> guided_tried, outline_tried;
};

// Appends `dm` to `list`, into a record of `pool` where one is left (no allocation for strings
// that fit the record's capacity).
void appendDataMatrix(std::vector<DataMatrixDetection>& list, std::vector<DataMatrixDetection>& pool,
                      const DataMatrixDetection& dm);

} // namespace fima::detect
