// The read paths beyond the paper's rule (docs/detector.md "Read paths"), and their false-read
// analysis: a boxed DAH Data Matrix alone (dmbox), and both ArUco ids with a marker registry
// (ids+registry). Every test that says "not a read" has a positive twin that says "a read" with
// the same options, so that it fails when a path reads too much or too little.
#include <gtest/gtest.h>

#include <algorithm>
#include <filesystem>
#include <random>

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "core/detect/dah/dah_layout.hpp"
#include "core/detect/dah/marker_registry.hpp"
#include "core/detect/dah/pattern_combiner.hpp"
#include "core/detect/detector.hpp"
#include "core/detect/workspace.hpp"
#include "core/marker/marker.hpp"
#include "core/marker/marker_ids.hpp"
#include "core/pose/pattern_points.hpp"
#include "core/pose/pose.hpp"
#include "core/sim/scene.hpp"
#include "tests/support/dah_marker.hpp"
#include "tests/support/id_collisions.hpp"
#include "tests/support/read_path_eval.hpp"
#include "tests/support/test_data.hpp"

using namespace fima;
using detect::ReadBy;

namespace {

constexpr int kK = marker::kDefaultIdCount;
const std::vector<std::string> kBothBoxes{"box_top_left", "box_bottom_right"};
const std::vector<std::string> kBothArucos{"aruco_top_right", "aruco_bottom_left"};

marker::Marker buildKind(marker::MarkerKind kind, const std::string& payload, double size_mm = 50) {
    marker::MarkerRequest r;
    r.kind = kind;
    r.payload = payload;
    r.size_mm = size_mm;
    return marker::buildMarker(r).value();
}
using test::dahMarker;

using test::idsOf;

// `extra` and 2000 random payloads: a plant's list in which the payloads under test must be found.
std::shared_ptr<const detect::MarkerRegistry> registryWith(const std::vector<std::string>& extra, int k = kK) {
    std::mt19937 rng(77);
    std::vector<std::string> payloads = extra;
    for (int i = 0; i < 2000; ++i)
        payloads.push_back("R-" + std::to_string(rng() % 100000000));
    return std::make_shared<const detect::MarkerRegistry>(detect::MarkerRegistry::build(payloads, k).value());
}

detect::DetectorOptions withPaths(bool dm_box_alone, std::shared_ptr<const detect::MarkerRegistry> registry) {
    detect::DetectorOptions o;
    o.read_dm_box_alone = dm_box_alone;
    o.registry = std::move(registry);
    return o;
}

sim::SceneOptions plainScene(std::uint32_t seed, std::vector<std::string> covered = {}) {
    sim::SceneOptions o;
    o.seed = seed;
    o.blur_sigma_px = 0.6;
    o.noise_sigma = 2.5;
    o.falloff = 0.2;
    o.background = static_cast<sim::Background>(seed % 4);
    o.covered_quads = std::move(covered);
    return o;
}

cv::Mat render(const marker::Marker& m, const sim::Pose& pose, const sim::SceneOptions& o) {
    return sim::renderScene(m, sim::CameraModel{}, pose, o).value().image;
}

std::vector<std::string> payloadsOf(const detect::DetectionResult& r) {
    std::vector<std::string> out;
    for (const auto& p : r.patterns)
        out.push_back(p.payload);
    std::sort(out.begin(), out.end());
    return out;
}

// `over`'s print (its pattern and a margin of card around it) pasted into `under`'s frame: two
// prints in one view, each on its own card.
cv::Mat pasteCard(const sim::Scene& under, const sim::Scene& over) {
    const sim::ImageQuad* q = over.quad("pattern");
    const cv::Point2d c = (q->corners[0] + q->corners[2]) * 0.5;
    std::vector<cv::Point> card;
    for (const auto& p : q->corners)
        card.emplace_back(c + (p - c) * 1.3);
    cv::Mat mask = cv::Mat::zeros(under.image.size(), CV_8UC1);
    cv::fillConvexPoly(mask, card, cv::Scalar(255));
    cv::Mat out = under.image.clone();
    over.image.copyTo(out, mask);
    return out;
}

} // namespace

// ---- dmbox ----

TEST(ReadPaths, ABoxedDahDataMatrixAloneReadsAsDmBoxWithItsPose) {
    const sim::CameraModel cam;
    pose::CameraIntrinsics intrinsics;
    intrinsics.matrix = cam.matrix();
    const double cell_mm = 50.0 * marker::dah::kCellUnits / marker::dah::kGridUnits;
    for (const char prefix : {marker::dah::kTopLeftPrefix, marker::dah::kBottomRightPrefix}) {
        // The DM region of a 50 mm pattern on its own: a dmbox marker of one cell's side.
        const marker::Marker m =
            buildKind(marker::MarkerKind::DataMatrixBox, prefix + std::string("ST-042/DOCK"), cell_mm);
        int read = 0;
        for (std::uint32_t i = 0; i < 12; ++i) {
            const sim::Pose truth = sim::facingPose(120 + 10 * i, 25.0 - 4 * i, 10, 30.0 * i);
            const cv::Mat img = render(m, truth, plainScene(i));
            EXPECT_TRUE(detect::detect(img, withPaths(false, nullptr)).patterns.empty()) << "the paper's rule only";
            const auto r = detect::detect(img, withPaths(true, nullptr));
            ASSERT_LE(r.patterns.size(), 1U);
            if (r.patterns.empty()) continue;
            ++read;
            const auto& p = r.patterns[0];
            EXPECT_EQ(p.payload, "ST-042/DOCK");
            EXPECT_EQ(p.read_by, ReadBy::DataMatrixBox);
            const bool tl = prefix == marker::dah::kTopLeftPrefix;
            EXPECT_EQ(p.found, tl ? detect::kTopLeftDm : detect::kBottomRightDm);
            EXPECT_EQ(p.id_top_right, idsOf("ST-042/DOCK").top_right);
            // The pose of the pattern frame from the box's four corners: the box's centre (the
            // dmbox marker's origin) lands where the camera saw it. Four corners are fewer than the
            // reader's rule asks by default (pose.min_corners 8); a plant may lower it to 4.
            EXPECT_EQ(pose::estimatePose(pose::patternCorrespondences(p, 50), intrinsics).status,
                      pose::PoseStatus::FewCorners);
            pose::PoseOptions four;
            four.validity.min_points = 4;
            four.validity.min_spread = 0;
            const auto est = pose::estimatePose(pose::patternCorrespondences(p, 50), intrinsics, std::nullopt, four);
            ASSERT_TRUE(est.valid()) << pose::statusName(est.status);
            EXPECT_EQ(est.points, 4);
            const auto cell = detect::dahCellCorners(tl ? detect::DahCell::TopLeft : detect::DahCell::BottomRight);
            const cv::Point2f c = (cell[0] + cell[2]) * 0.5F;
            const double unit = 50.0 / marker::dah::kGridUnits;
            const cv::Vec3d box_centre = est.camera_from_target.apply({c.x * unit, c.y * unit, 0});
            EXPECT_LT(cv::norm(box_centre - truth.translation), 0.02 * truth.translation[2]) << "view " << i;
            EXPECT_LT(pose::rotationAngleDeg(est.camera_from_target.rotation, truth.rotation), 3.0) << "view " << i;
        }
        EXPECT_GE(read, 11) << prefix;
    }
}

TEST(ReadPaths, ADahPatternWithBothArucosHiddenReadsAsDmBox) {
    const marker::Marker m = dahMarker("ST-042/DOCK");
    int read = 0;
    for (std::uint32_t i = 0; i < 10; ++i) {
        const cv::Mat img = render(m, sim::facingPose(200, 20, -10, 36.0 * i), plainScene(i, kBothArucos));
        EXPECT_TRUE(detect::detect(img, withPaths(false, nullptr)).patterns.empty());
        const auto r = detect::detect(img, withPaths(true, nullptr));
        for (const auto& p : r.patterns) {
            EXPECT_EQ(p.payload, "ST-042/DOCK");
            EXPECT_EQ(p.read_by, ReadBy::DataMatrixBox);
            EXPECT_EQ(p.found & (detect::kTopRightAruco | detect::kBottomLeftAruco), 0);
            ++read;
        }
        EXPECT_LE(r.patterns.size(), 1U) << "the two boxes are one pattern";
    }
    EXPECT_GE(read, 9);
}

TEST(ReadPaths, ABareDahDataMatrixIsNotARead) {
    // The same text as a read above, without its box: the dm kind of core/marker.
    const marker::Marker bare = buildKind(marker::MarkerKind::DataMatrix, "%ST-042/DOCK", 20);
    for (std::uint32_t i = 0; i < 8; ++i) {
        const cv::Mat img = render(bare, sim::facingPose(150, 15, 0, 45.0 * i), plainScene(i));
        const auto r = detect::detect(img, withPaths(true, registryWith({"ST-042/DOCK"})));
        EXPECT_TRUE(r.patterns.empty()) << "view " << i << ": " << r.patterns[0].payload;
        // The dm mode does read it: the symbol is there, only the box is missing.
        detect::DetectorOptions dm;
        dm.mode = detect::DetectMode::DataMatrix;
        const auto bare_read = detect::detect(img, dm);
        ASSERT_EQ(bare_read.data_matrices.size(), 1U) << "view " << i;
        EXPECT_EQ(bare_read.data_matrices[0].text, "%ST-042/DOCK");
    }
}

TEST(ReadPaths, AnUnprefixedBoxedDataMatrixIsNotADahRead) {
    const marker::Marker m = buildKind(marker::MarkerKind::DataMatrixBox, "ST-042/DOCK", 23.5);
    const cv::Mat img = render(m, sim::facingPose(150, 15, 0, 20), plainScene(1));
    EXPECT_TRUE(detect::detect(img, withPaths(true, nullptr)).patterns.empty());
    detect::DetectorOptions box;
    box.mode = detect::DetectMode::DataMatrixBox;
    ASSERT_EQ(detect::detect(img, box).data_matrices.size(), 1U); // decoded, just not a DAH region
}

TEST(ReadPaths, AWrongIdCountVetoesTheDmBoxRead) {
    // Printed with K = 2023, read with K = 1000: the ArUco markers in the pattern's cells carry
    // ids the payload does not map to, so the Data Matrix is not taken alone either.
    const marker::Marker m = dahMarker("ST-042/DOCK");
    const cv::Mat img = render(m, sim::facingPose(200, 15, 5, 10), plainScene(3));
    auto opt = withPaths(true, nullptr);
    ASSERT_EQ(detect::detect(img, opt).patterns.size(), 1U);
    opt.id_count = 1000;
    const auto r = detect::detect(img, opt);
    EXPECT_FALSE(r.arucos.empty());
    EXPECT_FALSE(r.data_matrices.empty());
    EXPECT_TRUE(r.patterns.empty());
}

// ---- ids+registry ----

TEST(ReadPaths, BothIdsOfARegisteredPayloadReadWithTheDataMatricesHidden) {
    const marker::Marker m = dahMarker("ST-042/DOCK");
    const auto registry = registryWith({"ST-042/DOCK"}), others = registryWith({});
    ASSERT_EQ(others->find(idsOf("ST-042/DOCK")).match, detect::MarkerRegistry::Match::None);
    int read = 0;
    for (std::uint32_t i = 0; i < 10; ++i) {
        const cv::Mat img = render(m, sim::facingPose(220, -20, 10, 36.0 * i), plainScene(i, kBothBoxes));
        EXPECT_TRUE(detect::detect(img, withPaths(true, nullptr)).patterns.empty()) << "without a registry";
        auto wrong_k = withPaths(true, registryWith({"ST-042/DOCK"}, 1000));
        EXPECT_TRUE(detect::detect(img, wrong_k).patterns.empty()) << "a registry of another K is not used";
        EXPECT_TRUE(detect::detect(img, withPaths(true, others)).patterns.empty())
            << "a print the registry does not hold (its 2000 others do not share its ids)";
        const auto r = detect::detect(img, withPaths(true, registry));
        ASSERT_LE(r.patterns.size(), 1U);
        if (r.patterns.empty()) continue;
        ++read;
        const auto& p = r.patterns[0];
        EXPECT_EQ(p.payload, "ST-042/DOCK");
        EXPECT_EQ(p.read_by, ReadBy::IdsRegistry);
        EXPECT_EQ(p.found, detect::kTopRightAruco | detect::kBottomLeftAruco);
        EXPECT_FALSE(p.dm_top_left);
        EXPECT_FALSE(p.dm_bottom_right);
        EXPECT_LT(p.layout_rms_px, 1.0);
        pose::CameraIntrinsics intrinsics;
        intrinsics.matrix = sim::CameraModel{}.matrix();
        const auto est = pose::estimatePose(pose::patternCorrespondences(p, 50), intrinsics);
        EXPECT_TRUE(est.valid());
        EXPECT_EQ(est.points, 8);
    }
    EXPECT_GE(read, 9);
}

TEST(ReadPaths, TwoRegisteredPatternsInOneFrameAreNeverMixed) {
    // A third registered payload has the first's top-right id and the second's bottom-left id: a
    // reader that paired markers across the two patterns would read it.
    const std::string mix = "MIX-STATION";
    const detect::IdPair want = idsOf(mix);
    std::string a, b;
    for (int i = 0; a.empty() || b.empty(); ++i) {
        const std::string p = "ST-" + std::to_string(i);
        const detect::IdPair ids = idsOf(p);
        if (a.empty() && ids.top_right == want.top_right && ids.bottom_left != want.bottom_left) a = p;
        if (b.empty() && ids.bottom_left == want.bottom_left && ids.top_right != want.top_right) b = p;
    }
    const auto registry = registryWith({a, b, mix});
    const marker::Marker ma = dahMarker(a), mb = dahMarker(b);
    const sim::CameraModel cam;
    int frames = 0;
    for (std::uint32_t i = 0; i < 8; ++i) {
        // Side by side, near each other, the same way up (the arrangement most like one print) or turned.
        const double roll = i % 2 == 0 ? 0 : 90.0 * i;
        const auto left =
            sim::renderScene(ma, cam, sim::facingPose(260, 10, 0, 0, {-36, 4.0 * i}), plainScene(i, kBothBoxes));
        const auto right = sim::renderScene(mb, cam, sim::facingPose(260, -10, 0, roll, {36, -4.0 * i}),
                                            plainScene(i + 100, kBothBoxes));
        ASSERT_TRUE(left && right);
        const cv::Mat both = pasteCard(*left, *right);
        const auto r = detect::detect(both, withPaths(true, registry));
        for (const auto& p : r.patterns) {
            EXPECT_NE(p.payload, mix) << "view " << i << ": one pattern's top right with the other's bottom left";
            EXPECT_EQ(p.read_by, ReadBy::IdsRegistry);
        }
        EXPECT_EQ(payloadsOf(r), (std::vector<std::string>{std::min(a, b), std::max(a, b)})) << "view " << i;
        ++frames;
    }
    EXPECT_EQ(frames, 8);
}

TEST(ReadPaths, ALoneArucoOfARegisteredPairIsNotARead) {
    const marker::Marker m = dahMarker("ST-042/DOCK");
    const auto registry = registryWith({"ST-042/DOCK"});
    for (const char* left_visible : {"aruco_top_right", "aruco_bottom_left"}) {
        std::vector<std::string> covered = kBothBoxes;
        covered.emplace_back(std::string(left_visible) == "aruco_top_right" ? "aruco_bottom_left" : "aruco_top_right");
        for (std::uint32_t i = 0; i < 4; ++i) {
            const cv::Mat img = render(m, sim::facingPose(220, 15, -5, 90.0 * i), plainScene(i, covered));
            const auto r = detect::detect(img, withPaths(true, registry));
            EXPECT_EQ(r.arucos.size(), 1U) << left_visible << " view " << i;
            EXPECT_TRUE(r.patterns.empty()) << left_visible << " view " << i;
        }
    }
    // A single ArUco marker whose id is a registered top-right id, on its own.
    marker::MarkerRequest req;
    req.kind = marker::MarkerKind::Aruco;
    req.aruco_id = idsOf("ST-042/DOCK").top_right;
    req.size_mm = 23.5;
    const marker::Marker single = marker::buildMarker(req).value();
    const auto r =
        detect::detect(render(single, sim::facingPose(150, 10, 0, 0), plainScene(5)), withPaths(true, registry));
    EXPECT_EQ(r.arucos.size(), 1U);
    EXPECT_TRUE(r.patterns.empty());
}

TEST(ReadPaths, CollidingIdPairsRefuseTheIdsRead) {
    const auto c = test::findIdCollision("ST-", kK);
    ASSERT_TRUE(c) << "no colliding payloads found";
    const marker::Marker m = dahMarker(c->first);
    const cv::Mat hidden = render(m, sim::facingPose(220, 15, 5, 30), plainScene(4, kBothBoxes));
    const cv::Mat visible = render(m, sim::facingPose(220, 15, 5, 30), plainScene(4));
    // Positive twin: with only one of the two registered, the ids name it.
    const auto r_one = detect::detect(hidden, withPaths(true, registryWith({c->first})));
    ASSERT_EQ(r_one.patterns.size(), 1U);
    EXPECT_EQ(r_one.patterns[0].payload, c->first);
    // Both registered: the registry lists the collision and the ids read is refused...
    const auto both = registryWith({c->first, c->second});
    bool listed = false;
    for (const auto& col : both->collisions())
        listed |= std::find(col.payloads.begin(), col.payloads.end(), c->first) != col.payloads.end();
    EXPECT_TRUE(listed);
    EXPECT_TRUE(detect::detect(hidden, withPaths(true, both)).patterns.empty());
    // ...while the Data Matrix still tells the two apart.
    const auto r = detect::detect(visible, withPaths(true, both));
    ASSERT_EQ(r.patterns.size(), 1U);
    EXPECT_EQ(r.patterns[0].payload, c->first);
    EXPECT_EQ(r.patterns[0].read_by, ReadBy::DataMatrix);
}

TEST(ReadPaths, WithEveryPathOnAFullPatternReadsByThePapersRule) {
    const marker::Marker m = dahMarker("ST-042/DOCK");
    const auto r = detect::detect(render(m, sim::facingPose(200, 15, 5, 30), plainScene(2)),
                                  withPaths(true, registryWith({"ST-042/DOCK"})));
    ASSERT_EQ(r.patterns.size(), 1U);
    EXPECT_EQ(r.patterns[0].read_by, ReadBy::DataMatrix);
    EXPECT_EQ(r.patterns[0].found, 0x0F);
}

// ---- the combiner's rules on exact detections ----

namespace {

// The sub-markers of payload's pattern as a homography from grid units puts them.
struct ExactPattern {
    std::vector<detect::DataMatrixDetection> dms;
    std::vector<detect::ArucoDetection> arucos;
};
detect::Corners cellAt(const cv::Matx33d& h, detect::DahCell cell) {
    detect::Corners q;
    const auto grid = detect::dahCellCorners(cell);
    for (std::size_t i = 0; i < 4; ++i) {
        const cv::Vec3d v = h * cv::Vec3d(grid[i].x, grid[i].y, 1);
        q[i] = cv::Point2f(static_cast<float>(v[0] / v[2]), static_cast<float>(v[1] / v[2]));
    }
    return q;
}
ExactPattern exactPattern(const std::string& payload, cv::Point2f centre, float px_per_unit = 10) {
    const cv::Matx33d h(px_per_unit, 0, centre.x, 0, -px_per_unit, centre.y, 0, 0, 1);
    const auto ids = marker::markerIds(payload, kK).value();
    ExactPattern e;
    for (const auto& [cell, prefix] : {std::pair{detect::DahCell::TopLeft, marker::dah::kTopLeftPrefix},
                                       std::pair{detect::DahCell::BottomRight, marker::dah::kBottomRightPrefix}}) {
        detect::DataMatrixDetection d;
        d.text = prefix + payload;
        d.has_box = true;
        d.box = cellAt(h, cell);
        e.dms.push_back(d);
    }
    detect::ArucoDetection tr, bl;
    tr.id = ids.top_right;
    tr.corners = cellAt(h, detect::DahCell::TopRight);
    bl.id = ids.bottom_left;
    bl.corners = cellAt(h, detect::DahCell::BottomLeft);
    e.arucos = {tr, bl};
    return e;
}

std::vector<detect::PatternDetection> combine(const std::vector<detect::DataMatrixDetection>& dms,
                                              const std::vector<detect::ArucoDetection>& arucos,
                                              const detect::DetectorOptions& options) {
    detect::CombinerScratch scratch;
    std::vector<detect::PatternDetection> out;
    detect::combinePatterns(dms, arucos, options, scratch, out);
    return out;
}

} // namespace

TEST(ReadPathRules, IdsReadIsRefusedWhereADataMatrixOfTheLayoutSaysOtherwise) {
    const auto e = exactPattern("ST-1", {300, 300});
    const auto registry = registryWith({"ST-1"});
    const auto opt = withPaths(true, registry);
    ASSERT_EQ(combine({}, e.arucos, opt).size(), 1U); // positive twin
    EXPECT_EQ(combine({}, e.arucos, opt)[0].read_by, ReadBy::IdsRegistry);
    // A Data Matrix in the top-left cell with another payload (a sticker over the print).
    auto other = exactPattern("ST-2", {300, 300}).dms[0];
    EXPECT_TRUE(combine({other}, e.arucos, opt).empty());
    // A bottom-right region ('&') decoded in the top-left cell: not this layout. (Without the
    // dmbox read, which would take that region alone, as a pattern of its own up and left.)
    auto swapped = e.dms[1];
    swapped.box = e.dms[0].box;
    const auto ids_only = withPaths(false, registry);
    EXPECT_TRUE(combine({swapped}, e.arucos, ids_only).empty());
    EXPECT_EQ(combine({}, e.arucos, ids_only).size(), 1U);
    for (const auto& p : combine({swapped}, e.arucos, opt))
        EXPECT_NE(p.read_by, ReadBy::IdsRegistry);
    // The right Data Matrix there: a paper's read, not an ids read.
    const auto paper = combine({e.dms[0]}, e.arucos, opt);
    ASSERT_EQ(paper.size(), 1U);
    EXPECT_EQ(paper[0].read_by, ReadBy::DataMatrix);
}

TEST(ReadPathRules, IdsReadNeedsOnePartnerInTheDiagonalCell) {
    const auto e = exactPattern("ST-1", {300, 300});
    const auto opt = withPaths(true, registryWith({"ST-1"}));
    // Two candidates for the bottom-left marker (a duplicate a few px off): ambiguous, refused.
    auto twin = e.arucos[1];
    for (auto& c : twin.corners)
        c += cv::Point2f(3, 2);
    EXPECT_TRUE(combine({}, {e.arucos[0], e.arucos[1], twin}, opt).empty());
    // The bottom-left marker where the top-right one should be (roles swapped): not a read.
    auto tr_as_bl = e.arucos[0], bl_as_tr = e.arucos[1];
    std::swap(tr_as_bl.corners, bl_as_tr.corners);
    EXPECT_TRUE(combine({}, {tr_as_bl, bl_as_tr}, opt).empty());
    // The bottom-left marker half a cell off, or turned a quarter: not one print.
    auto off = e.arucos[1];
    for (auto& c : off.corners)
        c += cv::Point2f(40, 0);
    EXPECT_TRUE(combine({}, {e.arucos[0], off}, opt).empty());
    auto turned = e.arucos[1];
    std::rotate(turned.corners.begin(), turned.corners.begin() + 1, turned.corners.end());
    EXPECT_TRUE(combine({}, {e.arucos[0], turned}, opt).empty());
}

TEST(ReadPathRules, IdsReadTakesOneCornerAnOccluderPulledOffButNotAnotherPrintsSquare) {
    const auto e = exactPattern("ST-1", {300, 300});
    auto opt = withPaths(true, registryWith({"ST-1"}));
    const float cell = static_cast<float>(cv::norm(e.arucos[1].corners[1] - e.arucos[1].corners[0]));
    // A corner of the bottom-left marker a quarter of a cell off its square: its bits decoded, its
    // outline did not follow the print.
    auto pulled = e.arucos[1];
    pulled.corners[2] += cv::Point2f(0.25F * cell, 0.2F * cell);
    const auto read = combine({}, {e.arucos[0], pulled}, opt);
    ASSERT_EQ(read.size(), 1U);
    EXPECT_EQ(read[0].read_by, ReadBy::IdsRegistry);
    EXPECT_EQ(read[0].payload, "ST-1");
    EXPECT_LT(read[0].layout_rms_px, 0.05); // the seven others fit the layout exactly
    // The outer corners come from the seven, not from the pulled one.
    const auto full = combine({}, e.arucos, opt);
    ASSERT_EQ(full.size(), 1U);
    for (std::size_t c = 0; c < 4; ++c)
        EXPECT_LT(cv::norm(read[0].outer[c] - full[0].outer[c]), 0.05) << c;
    // Its first corner pulled, the bottom-left square no longer places the top-right one (its own
    // anchor is bent), while the top-right one still places it: one of the two suffices.
    auto far = e.arucos[1];
    far.corners[0] += cv::Point2f(0.21F * cell, -0.21F * cell);
    const auto far_read = combine({}, {e.arucos[0], far}, opt);
    ASSERT_EQ(far_read.size(), 1U);
    EXPECT_EQ(far_read[0].read_by, ReadBy::IdsRegistry);
    // The option off: the eight corners must fit and both squares place each other; neither holds.
    opt.ids_drop_one_corner = false;
    EXPECT_TRUE(combine({}, {e.arucos[0], pulled}, opt).empty());
    EXPECT_TRUE(combine({}, {e.arucos[0], far}, opt).empty());
    opt.ids_drop_one_corner = true;
    // A square of another print at the partner's place, 1.25 times its size: its centre is where
    // the layout wants it (both anchors agree), its corners are not, and leaving one out does not
    // make it fit.
    auto bigger = e.arucos[1];
    const cv::Point2f centre = (bigger.corners[0] + bigger.corners[2]) * 0.5F;
    for (auto& c : bigger.corners)
        c = centre + (c - centre) * 1.25F;
    EXPECT_TRUE(combine({}, {e.arucos[0], bigger}, opt).empty());
    // With a corner pulled too: still not one print.
    bigger.corners[2] += cv::Point2f(0.25F * cell, 0.2F * cell);
    EXPECT_TRUE(combine({}, {e.arucos[0], bigger}, opt).empty());
}

TEST(ReadPathRules, DmBoxIsRefusedWhereAnArucoOfTheLayoutSaysOtherwise) {
    const auto e = exactPattern("ST-1", {300, 300});
    const auto opt = withPaths(true, nullptr);
    const auto alone = combine({e.dms[0]}, {}, opt);
    ASSERT_EQ(alone.size(), 1U);
    EXPECT_EQ(alone[0].read_by, ReadBy::DataMatrixBox);
    EXPECT_EQ(combine({e.dms[0], e.dms[1]}, {}, opt)[0].found, detect::kTopLeftDm | detect::kBottomRightDm);
    auto wrong = e.arucos[0];
    wrong.id = (wrong.id + 1) % kK;
    EXPECT_TRUE(combine({e.dms[0]}, {wrong}, opt).empty());
    // An ArUco of another id elsewhere in the frame does not matter.
    for (auto& c : wrong.corners)
        c += cv::Point2f(400, 0);
    EXPECT_EQ(combine({e.dms[0]}, {wrong}, opt).size(), 1U);
    // A bare symbol (dm mode's detections: no finder box found) is no DAH region.
    auto bare = e.dms[0];
    bare.has_box = false;
    EXPECT_TRUE(combine({bare}, {}, opt).empty());
    EXPECT_TRUE(combine({bare}, e.arucos, opt).empty());
    // Not a payload a generator prints (invalid UTF-8).
    auto bad = e.dms[0];
    bad.text = "%\xC3";
    EXPECT_TRUE(combine({bad}, {}, opt).empty());
}

// ---- negatives ----

TEST(ReadPaths, NothingIsReadInTheThirdPartyImages) {
    FIMA_REQUIRE_SHARED_DATA(data);
    namespace fs = std::filesystem;
    const auto registry = registryWith({});
    auto opt = withPaths(true, registry);
    opt.min_marker_side_px = 16;
    int images = 0, sub_markers = 0;
    for (const char* folder : {"realworld/negatives/falsepositives-1", "realworld/datamatrix/datamatrix-1",
                               "realworld/datamatrix/datamatrix-2", "realworld/datamatrix/datamatrix-4",
                               "realworld/aruco/opencv-tutorial"}) {
        for (const auto& entry : fs::directory_iterator(data / folder)) {
            const auto ext = entry.path().extension().string();
            if (ext != ".png" && ext != ".jpg" && ext != ".jpeg") continue;
            const cv::Mat gray = cv::imread(entry.path().string(), cv::IMREAD_GRAYSCALE);
            ASSERT_FALSE(gray.empty()) << entry.path();
            ++images;
            const auto r = detect::detect(gray, opt);
            sub_markers += static_cast<int>(r.arucos.size() + r.data_matrices.size());
            EXPECT_TRUE(r.patterns.empty()) << entry.path() << ": '" << r.patterns[0].payload << "'";
        }
    }
    std::printf("third-party images: %d, %d sub-markers decoded, 0 patterns expected\n", images, sub_markers);
    EXPECT_GT(images, 80);
}

// ---- the paths measured (bench/read_paths_eval.cpp prints the full table) ----

// A small run of the evaluation: only invariants are asserted (no rate floors; the table in
// docs/detector.md has the figures). Each option set reads every frame the one before it read,
// and no pattern is ever read with another payload. The 350 mm set holds the frame on which
// ZXing once threw from inside detect().
TEST(ReadPathsEval, EachPathKeepsTheReadsBeforeItAndNoneIsWrong) {
    const test::ViewRange random_views{}, at_350{0, 0, 30, 1.0, 350}, at_550{0, 0, 30, 1.0, 550};
    for (const test::ViewSet& set :
         {test::ViewSet{"clean", 16, 0, random_views, 7}, test::ViewSet{"occluded", 16, 10, random_views, 11},
          test::ViewSet{"350 mm", 10, 0, at_350, 350}, test::ViewSet{"550 mm", 10, 0, at_550, 550}}) {
        const auto e = test::evaluateReadPaths(set);
        std::printf("%-9s", set.name.c_str());
        for (std::size_t k = 0; k < test::kPathSets; ++k) {
            const auto& t = e.tally[k];
            std::printf("  %s %d/%d", test::kPathSetNames[k], t.read, t.frames);
            EXPECT_EQ(t.wrong, 0) << set.name << ", " << test::kPathSetNames[k];
        }
        std::printf("\n");
        EXPECT_EQ(e.monotonic_violations, 0) << set.name;
    }
}
