// What the detector finds: value types only.
// Thread-safety: value types; reentrant.
#pragma once

#include <array>
#include <cstdint>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include <opencv2/core.hpp>

namespace fima::detect {

// Four image corners (px, OpenCV convention), in the order top-left, top-right, bottom-right,
// bottom-left of the marker as printed (docs/dah-pattern.md §3.3).
using Corners = std::array<cv::Point2f, 4>;

struct ArucoDetection {
    int id = -1;
    Corners corners;
    int hamming = 0;          // bits corrected
    int margin_bits = 0;      // distance to the next-nearest code minus `hamming`
    double contrast = 0;      // white minus black level, grey levels
    double decode_margin = 0; // smallest |bit - threshold| / contrast over the 36 data bits (0..0.5)
};

struct DataMatrixDetection {
    std::string text;        // as decoded, prefix included for DAH regions
    std::string bytes;       // dm mode: the raw decoded bytes (ECI payloads differ from `text`)
    int symbol_size = 0;     // n of the n x n symbol
    Corners box;             // finder box outer corners, oriented by the symbol (L finder at left/bottom)
    bool has_box = false;    // false for a bare Data Matrix (dm mode): `box` is then the symbol's outline
    double finder_score = 0; // share of L-finder and clock-track modules sampled as expected (0..1)
    double contrast = 0;
    bool joint = false;    // read together with its pattern's other symbol (DetectorOptions::read_dm_jointly)
    bool registry = false; // not decoded: matched with a registered payload's symbol (read_dm_by_registry)
};

// Which sub-markers of a DAH pattern were found.
enum SubMarker : std::uint8_t {
    kTopLeftDm = 1 << 0,
    kTopRightAruco = 1 << 1,
    kBottomRightDm = 1 << 2,
    kBottomLeftAruco = 1 << 3,
};

// How a pattern's payload was established: the read paths of docs/detector.md, each optional in
// DetectorOptions. The values are those of protocol::ReadBy (5 and up for paths to come).
enum class ReadBy : std::uint8_t {
    None = 0,            // not a read (a record never filled by the detector)
    DataMatrix = 1,      // the paper's rule: a decoded Data Matrix and an ArUco of its pattern
    DataMatrixBox = 2,   // a decoded Data Matrix whose finder box was found, no ArUco bound to it
    IdsRegistry = 3,     // no Data Matrix: both ArUco ids, in one pattern's geometry, name one registered payload
    Tracked = 4,         // continued from earlier frames of a sequence (core/pose/pattern_tracks.hpp): set by
                         // the pipeline's ordered stage, never by the detector of one frame
    JointDataMatrix = 5, // its two Data Matrix symbols, neither readable alone, read together (with or
                         // without an ArUco of the pattern)
    RegistrySymbol = 6,  // a Data Matrix symbol no decoder could read, matched codeword by codeword with the
                         // symbol a registered payload prints there (core/detect/datamatrix/dm_registry.hpp)
};

// "none", "dm+aruco", "dmbox", "ids+registry", "tracked", "dm-joint", "dm+registry" (fima detect --json).
[[nodiscard]] constexpr std::string_view readByName(ReadBy r) {
    switch (r) {
    case ReadBy::None:
        return "none";
    case ReadBy::DataMatrix:
        return "dm+aruco";
    case ReadBy::DataMatrixBox:
        return "dmbox";
    case ReadBy::IdsRegistry:
        return "ids+registry";
    case ReadBy::Tracked:
        return "tracked";
    case ReadBy::JointDataMatrix:
        return "dm-joint";
    case ReadBy::RegistrySymbol:
        return "dm+registry";
    }
    return "unknown";
}

struct PatternDetection {
    std::string payload;
    ReadBy read_by = ReadBy::None;
    int id_top_right = -1; // expected (from the payload) and, where found, seen
    int id_bottom_left = -1;
    std::uint8_t found = 0; // SubMarker bits
    Corners outer;          // the pattern's four outer corners, inferred through the layout
    std::optional<DataMatrixDetection> dm_top_left, dm_bottom_right;
    std::optional<ArucoDetection> aruco_top_right, aruco_bottom_left;
    double layout_rms_px = 0; // RMS of the found corners against the layout homography
};

struct StageTimes {
    double preprocess_ms = 0; // pyramid, threshold
    double contours_ms = 0;   // contour search and filter
    double refine_ms = 0;     // full-resolution corner refinement
    double decode_ms = 0;     // sampling, dictionary, ZXing, and the read paths below
    double combine_ms = 0;    // the paper's rule, dmbox and ids+registry
    double total_ms = 0;
    // The read paths beyond the paper's rule (docs/detector.md "Read paths"), each inside
    // decode_ms: the registry symbol match (dm+registry), the joint read of two symbols
    // (dm-joint), the guided search at predicted cells, the merged-outline search (its own
    // guided pass and combination included).
    double registry_ms = 0;
    double joint_ms = 0;
    double guided_ms = 0;
    double outline_ms = 0;
};

struct DetectionResult {
    std::vector<PatternDetection> patterns;         // dah mode
    std::vector<ArucoDetection> arucos;             // every ArUco decoded (all modes)
    std::vector<DataMatrixDetection> data_matrices; // every Data Matrix decoded (dah, dm, dmbox)
    StageTimes times;
    int candidates_aruco = 0;
    int candidates_dm = 0;
    // Data Matrix module grids handed to ZXing (not found in the detector's cache of grids seen
    // lately). Where this is 0, a Detector's frame allocated nothing in dah and dmbox mode.
    int zxing_grid_reads = 0;
    // Decodes the guided search tried at predicted cells not read yet (dah mode): 0 for a frame
    // whose patterns were all read whole before it.
    int guided_decodes = 0;
    // Decodes the merged-outline search tried (dah mode, frames that read nothing otherwise).
    int outline_decodes = 0;
    // Finder boxes re-read softly after their hard read failed (dm_soft.hpp; at most
    // kSoftReadsPerFrame a frame).
    int soft_reads = 0;
};

} // namespace fima::detect
