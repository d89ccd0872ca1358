// Options of the detector. Every field says what it buys and what it costs; the defaults are the
// ones the tests and benchmarks use.
#pragma once

#include <memory>

#include "core/detect/aruco/aruco_dictionary.hpp"
#include "core/detect/dah/marker_registry.hpp"
#include "core/marker/marker_ids.hpp"

namespace fima::detect {

enum class DetectMode {
    Dah,           // DAH patterns (the product)
    Aruco,         // single ArUco markers of `dictionary`
    DataMatrix,    // bare Data Matrix symbols, whole frame
    DataMatrixBox, // Data Matrix symbols in their finder box
};

struct DetectorOptions {
    DetectMode mode = DetectMode::Dah;

    // The ArUco dictionary (tag36h10 in FiMa's orientation by default). Shared, read-only.
    std::shared_ptr<const ArucoDictionary> dictionary = ArucoDictionary::tag36h10();

    // id count K of the DAH id mapping (docs/dah-pattern.md §5).
    int id_count = marker::kDefaultIdCount;

    // Smallest sub-marker side, in full-resolution px, that must be found. Candidates are searched
    // on the coarsest pyramid level where such a marker still spans `min_side_at_level` px: a
    // larger value is faster (coarser level), a smaller one finds smaller (farther) markers.
    double min_marker_side_px = 24;
    double min_side_at_level = 12;
    // Coarser octaves searched as well: each finds markers twice as large as the one before,
    // whose modules would be too wide for the threshold window at the finer level. Each costs
    // a quarter of the one before.
    int extra_levels = 2;

    // Adaptive threshold on each candidate level: window (odd, px at that level; about twice the
    // smallest marker there, so that large dark blocks of a marker stay dark) and offset C.
    int threshold_window = 25;
    double threshold_offset = 7;

    // Candidates closer than this to the image border (px, full resolution, counted from the
    // centre of the outermost pixels of the level a candidate was found on) are dropped: their
    // quiet zone is not in view.
    double border_margin_px = 2;

    // ArUco decoding: bits corrected at most (<= the dictionary's correction capability; each
    // extra bit multiplies the chance of a false id by ~10 on random texture), border modules
    // that may be wrong (occlusion), and the least white-minus-black contrast in grey levels.
    int max_hamming = 4;
    int max_border_errors = 5;
    double min_contrast = 12;

    // Data Matrix: the least share of finder/clock modules that must be sampled as expected
    // before ZXing is asked (a cheap filter against non-symbols).
    double min_finder_score = 0.70;

    // DAH: decode the cells that every decoded sub-marker predicts, where the contour filter
    // found nothing (sub-markers whose outline an occluder broke). Costs one decode attempt per
    // missing cell of a pattern in view; never binds a cell that disagrees with the CRC mapping.
    bool guided_search = true;
    // Guided search from an ArUco marker whose predicted cells hold nothing: try again with each
    // of its corners in turn put where the other three make the square a parallelogram (an
    // occluder that pulled one corner of a marker whose bits still decode throws every
    // prediction off). Costs up to four times the decode attempts of that marker's cells, only
    // where nothing was found; binds nothing the first search would not (a Data Matrix must map
    // to the marker's id).
    bool guided_corner_repair = true;
    // Where a frame reads no pattern: candidate quads no decoded sub-marker explains are tried as
    // merged outlines (guided_search.hpp: a whole pattern, or two neighbouring cells, whose borders
    // an occluder on the white gaps joined into one contour), their cells decoded, and the guided
    // search and the combiner run again. Buys patterns whose every cell an occluder bridged to a
    // neighbour. Costs a check of the white gaps per unexplained quad and up to eight decode
    // attempts where they show, only in frames that read nothing otherwise (measured: nothing on
    // textured frames without a pattern; nothing in a docking approach that reads). Risks: none
    // beyond the decoders' own (more quads decoded; every bind rule holds).
    bool merged_outline_search = true;

    // Read paths beyond the paper's rule (one Data Matrix and one ArUco of the pattern; docs/detector.md
    // "Read paths"). Each pattern says which path read it (PatternDetection::read_by); the paper's
    // rule always comes first.
    //
    // dmbox: a decoded DAH Data Matrix (`%` or `&` prefix) whose finder box was found is a pattern
    // by itself when no ArUco binds to it; the outer corners (and the pose) come from the box's
    // corners alone (and its friend's, if found). Buys reads where both ArUco markers are hidden
    // or broken. Risks: a pose from one 8a square is less exact than from the pattern (a lever of
    // 17/8 to the outer corners; docs/pose.md has the measured figures); any boxed Data Matrix
    // whose text starts with `%` or `&` reads as a DAH pattern. Refused where an ArUco decoded in
    // the pattern's ArUco cells carries an id the payload does not map to (a wrong `id_count`).
    bool read_dm_box_alone = true;

    // Joint Data Matrix reading (dm_joint.hpp): two finder boxes where one layout puts the
    // top-left and bottom-right cells, neither of whose symbols decodes alone, are read together
    // (the data codewords where they disagree become Reed-Solomon erasures). What it reads binds
    // like any decoded Data Matrix; the pattern says ReadBy::JointDataMatrix. Buys patterns with
    // an occluder on each Data Matrix. Costs nothing where every symbol decodes. Risks: a
    // Reed-Solomon miscorrection within the radius left after two spare codewords, which must
    // also match the other symbol's error-correction codewords and be a valid payload.
    bool read_dm_jointly = true;

    // Soft Data Matrix re-read (dm_soft.hpp): a finder box whose hard-sampled symbol did not decode
    // is sampled again as grey levels, the blur measured on its known modules is undone, and the
    // least reliable codewords go to Reed-Solomon as erasures. Buys far and blurred symbols
    // (modules of ~2 px) and slightly more damaged ones. Costs ~0.05 ms per failed finder box
    // (nothing where every symbol decodes), at most kSoftReadsPerFrame (8) boxes a frame. Risks: a
    // Reed-Solomon miscorrection within the radius left after two spare codewords, whose text must
    // still decode and bind by the usual rules.
    bool read_dm_soft = true;

    // ids+registry: where no Data Matrix of a pattern decodes (long range, occlusion), its two ArUco
    // markers in the top-right and bottom-left cells of one layout name the payload, if exactly one
    // payload of this registry maps to their ordered id pair. Null: off. Used only when its
    // idCount() equals `id_count`. Buys reads beyond the Data Matrix's range. Risks: a print whose
    // payload is not in the registry but shares a registered payload's id pair reads as that
    // payload (about size / 4.1 million per unregistered print at K = 2023): the registry must
    // hold every payload printed in the plant. Payloads sharing a pair never read by ids.
    // Shared and read-only: a copy of the options costs a reference count.
    std::shared_ptr<const MarkerRegistry> registry;

    // dm+registry (dm_registry.hpp): a finder box whose symbol neither ZXing nor the joint read can
    // read is matched, codeword by codeword, with the symbol each payload of `registry` prints in
    // that cell: enough of its error-correction codewords must agree exactly that a chance
    // agreement with any registered symbol has odds of 1e-12 (8 of 14 with 2000 payloads), and
    // no other registered symbol half as many. What it matches binds like a decoded Data Matrix; the
    // pattern says ReadBy::RegistrySymbol where none of its symbols decoded. Needs `registry`.
    // Buys patterns whose symbols each lost too many codewords to decode (heavy occlusion).
    // Risks: another print's symbol (or texture) agreeing by chance: at most 1e-12 per failed box
    // whatever the registry's size; an unregistered payload is never
    // read as a registered one (Reed-Solomon gives every payload its own error-correction
    // codewords). Costs ~30 us per failed box with 2000 payloads.
    bool read_dm_by_registry = true;

    // ids+registry under occlusion: where the eight corners of the two ArUco markers do not fit
    // one layout, seven of them may (the corner an occluder pulled off a square whose bits still
    // decoded is left out of the fit and of the outer corners). Buys ids reads of occluded
    // patterns. Risks: a looser check that the two squares are one print; the pair must still
    // be each other's partner in the layout and name exactly one registered payload.
    bool ids_drop_one_corner = true;

    // dm mode: where ZXing's detector reads nothing in a candidate outline, read the bare symbol
    // by its own L finder and clock tracks (datamatrix/dm_clock_grid.hpp): perspective, modules of
    // uneven width, low contrast, damage. Costs a warp and the finder search per candidate (most
    // stop there: no L finder), more where one is found.
    bool read_bare_by_finder = true;

    // Refine corners on the full-resolution image by fitting lines to the edges (sub-pixel,
    // robust to a hidden corner). Costs ~20 us per quad.
    bool refine_corners = true;
};

} // namespace fima::detect
