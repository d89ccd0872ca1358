// The machinery of `fima eval table1` (eval/): the dataset's ground truth, its JSON and reuse, the
// readers' judging (a marker not in an image is never found), the metrics and the report.
#include <gtest/gtest.h>

#include <algorithm>
#include <filesystem>
#include <fstream>
#include <set>

#include <opencv2/imgproc.hpp>

#include "eval/dataset.hpp"
#include "eval/metrics.hpp"
#include "eval/readers.hpp"
#include "eval/report.hpp"
#include "eval/table1.hpp"
#include "tests/support/temp_dir.hpp"

namespace fima::eval {
namespace {

// Half the appliance's resolution (a quarter of the rendering) and the nearer half of the range,
// where every marker reads at that resolution.
DatasetSpec smallSpec() {
    DatasetSpec s;
    s.views = 1;
    s.occluded = 2;
    s.camera.geometry = {640, 360, 300, 300, 319.5, 179.5};
    s.max_distance_mm = 150;
    return s;
}

TEST(EvalDataset, PlanHasEveryGroupAndIsRepeatable) {
    DatasetSpec s = smallSpec();
    s.views = 2;
    auto a = planDataset(s), b = planDataset(s);
    ASSERT_TRUE(a && b);
    ASSERT_EQ(a->size(), 4U * (4 * 2 + 2));
    std::set<std::string> files;
    for (std::size_t i = 0; i < a->size(); ++i) {
        const ViewTruth& v = (*a)[i];
        EXPECT_EQ(toJson(v), toJson((*b)[i])); // same seed, same views
        files.insert(v.file);
        EXPECT_GE(v.distance_mm, s.min_distance_mm - 1e-9);
        EXPECT_LE(v.distance_mm, s.max_distance_mm + 1e-9);
        EXPECT_LE(v.view_angle_deg, s.max_tilt_deg + 1e-6);
        if (v.occluded) {
            EXPECT_EQ(v.imaging.occluding_circles, 10);
            EXPECT_NE(v.imaging.occluder_seed, 0U);
        }
        if (v.kind == marker::MarkerKind::Aruco || v.kind == marker::MarkerKind::Dah) { EXPECT_GE(v.aruco_id, 0); }
    }
    EXPECT_EQ(files.size(), a->size());
    s.seed = 7;
    auto c = planDataset(s);
    ASSERT_TRUE(c);
    EXPECT_NE((*c)[0].payload + std::to_string((*c)[0].distance_mm),
              (*a)[0].payload + std::to_string((*a)[0].distance_mm));
}

TEST(EvalDataset, RefusesBadSpecs) {
    DatasetSpec s = smallSpec();
    s.views = 0;
    EXPECT_FALSE(planDataset(s));
    s = smallSpec();
    s.min_distance_mm = 300;
    EXPECT_FALSE(planDataset(s));
    s = smallSpec();
    s.max_tilt_deg = 85;
    EXPECT_FALSE(planDataset(s));
}

// The truth's corners are where the marker's world corners project, the occluders lie on the
// marker, and the image shows the marker there (dark ink inside, as the detector finds it).
TEST(EvalDataset, GroundTruthMatchesTheImage) {
    auto plan = planDataset(smallSpec());
    ASSERT_TRUE(plan);
    const DatasetSpec spec = smallSpec();
    int dah_checked = 0;
    for (ViewTruth v : *plan) {
        if (v.occluded && v.index > 0) continue; // one occluded image per marker
        auto m = markerOf(v, spec.size_mm);
        ASSERT_TRUE(m);
        auto image = renderView(v, *m, spec.camera.geometry);
        ASSERT_TRUE(image) << image.error().message;
        ASSERT_EQ(v.quads.size(), m->quads.size());
        for (std::size_t q = 0; q < v.quads.size(); ++q) {
            for (std::size_t k = 0; k < 4; ++k) {
                const cv::Point2d p = sim::projectPoint(spec.camera.geometry, v.pose, m->quads[q].corners[k]);
                EXPECT_NEAR(cv::norm(p - v.quads[q].corners[k]), 0, 1e-9);
            }
        }
        const double h = spec.size_mm / 2;
        std::vector<cv::Point2f> outline;
        for (const auto& c : {marker::WorldPoint{-h, h}, {h, h}, {h, -h}, {-h, -h}})
            outline.emplace_back(sim::projectPoint(spec.camera.geometry, v.pose, c));
        EXPECT_EQ(static_cast<int>(v.occluder_list.size()), v.occluded ? 10 : 0);
        for (const auto& o : v.occluder_list)
            EXPECT_GE(cv::pointPolygonTest(outline, o.centre, false), 0) << v.file;
        if (v.kind == marker::MarkerKind::Dah && !v.occluded) {
            // The FiMa reader's outer corners of the true pattern sit on the truth's.
            detect::DetectionResult r = detect::detect(*image, readerOptions(Reader::DahFima, nullptr));
            for (const auto& p : r.patterns) {
                if (p.payload != v.payload) continue;
                const sim::ImageQuad* truth = nullptr;
                for (const auto& q : v.quads) {
                    if (q.name == "pattern") truth = &q;
                }
                ASSERT_NE(truth, nullptr);
                for (std::size_t k = 0; k < 4; ++k)
                    EXPECT_LT(cv::norm(cv::Point2d(p.outer[k]) - truth->corners[k]), 2.0) << v.file;
                ++dah_checked;
            }
        }
    }
    EXPECT_GE(dah_checked, 3); // of the four clean DAH views
}

TEST(EvalDataset, ViewJsonRoundTripsAndIsValidated) {
    auto plan = planDataset(smallSpec());
    ASSERT_TRUE(plan);
    ViewTruth v = plan->back(); // occluded
    auto m = markerOf(v, 50);
    ASSERT_TRUE(m);
    ASSERT_TRUE(renderView(v, *m, smallSpec().camera.geometry));
    const nlohmann::json j = toJson(v);
    auto back = viewFromJson(nlohmann::json::parse(j.dump()));
    ASSERT_TRUE(back) << back.error().message;
    EXPECT_EQ(toJson(*back), j);

    const auto refused = [&](const std::function<void(nlohmann::json&)>& edit, const std::string& fragment) {
        nlohmann::json bad = j;
        edit(bad);
        auto r = viewFromJson(bad);
        ASSERT_FALSE(r) << fragment;
        EXPECT_NE(r.error().message.find(fragment), std::string::npos) << r.error().message;
    };
    refused([](nlohmann::json& b) { b.erase("payload"); }, "missing field 'payload'");
    refused([](nlohmann::json& b) { b["background"] = "forest"; }, "unknown background");
    refused([](nlohmann::json& b) { b["marker"] = "qr"; }, "unknown marker kind");
    refused([](nlohmann::json& b) { b["file"] = "../x.png"; }, "inside the dataset folder");
    refused([](nlohmann::json& b) { b["camera_from_marker"]["rotation"][0][0] = 2.0; }, "not a rotation");
    refused([](nlohmann::json& b) { b["imaging"]["gamma"] = "one"; }, "'gamma' must be a number");
    refused([](nlohmann::json& b) { b["imaging"]["seed"] = -1; }, "'seed' must be an unsigned");
    refused([](nlohmann::json& b) { b["corners_px"]["pattern"] = {{1, 2}}; }, "4 corners");

    auto spec = specFromJson(toJson(smallSpec()));
    ASSERT_TRUE(spec);
    EXPECT_EQ(toJson(*spec), toJson(smallSpec()));
    nlohmann::json bad = toJson(smallSpec());
    bad["views"] = 0;
    EXPECT_FALSE(specFromJson(bad));
}

// A marker that is not in the image is never found, by any reader; a result that is not the
// truth counts as wrong.
TEST(EvalReaders, AbsentMarkerIsNeverFound) {
    auto plan = planDataset(smallSpec());
    ASSERT_TRUE(plan);
    auto registry = plantRegistry({}, 100);
    ASSERT_TRUE(registry);
    MarkerReaders readers(*registry);
    for (ViewTruth v : *plan) {
        if (v.occluded) continue;
        v.imaging.draw_marker = false;
        auto m = markerOf(v, 50);
        ASSERT_TRUE(m);
        auto image = renderView(v, *m, smallSpec().camera.geometry);
        ASSERT_TRUE(image);
        for (const Reader r : readersFor(v.kind)) {
            const ReadOutcome o = readers.read(r, *image, v);
            EXPECT_FALSE(o.found) << readerKey(r) << " " << v.file;
            EXPECT_GE(o.time_ms, 0);
        }
    }
}

TEST(EvalReaders, JudgeCountsOnlyTheTruthAsFound) {
    ViewTruth truth;
    truth.payload = "ST-0042";
    truth.aruco_id = 17;
    detect::DetectionResult r;
    r.patterns.resize(2);
    r.patterns[0].payload = "ST-0043";
    EXPECT_FALSE(judge(Reader::DahFima, r, truth).found);
    r.patterns[1].payload = "ST-0042";
    r.patterns[1].read_by = detect::ReadBy::IdsRegistry;
    ReadOutcome o = judge(Reader::DahFima, r, truth);
    EXPECT_TRUE(o.found);
    EXPECT_EQ(o.wrong, 1);
    EXPECT_EQ(o.read_by, "ids+registry");
    r.arucos.resize(1);
    r.arucos[0].id = 18;
    EXPECT_FALSE(judge(Reader::Aruco, r, truth).found);
    EXPECT_EQ(judge(Reader::Aruco, r, truth).wrong, 1);
    r.arucos[0].id = 17;
    EXPECT_TRUE(judge(Reader::Aruco, r, truth).found);
    r.data_matrices.resize(1);
    r.data_matrices[0].text = "%ST-0042"; // a DAH region's text is not the bare symbol's payload
    EXPECT_FALSE(judge(Reader::DataMatrix, r, truth).found);
    r.data_matrices[0].text = "ST-0042";
    EXPECT_TRUE(judge(Reader::DataMatrixBox, r, truth).found);
}

TEST(EvalMetrics, RatesTimesAndBins) {
    std::vector<Sample> samples;
    const auto add = [&](Reader r, bool occluded, double d, double angle, bool found, int wrong, double ms) {
        Sample s;
        s.reader = r;
        s.occluded = occluded;
        s.distance_mm = d;
        s.view_angle_deg = angle;
        s.outcome.found = found;
        s.outcome.wrong = wrong;
        s.outcome.time_ms = ms;
        samples.push_back(s);
    };
    add(Reader::DahFima, false, 60, 5, true, 0, 2);
    add(Reader::DahFima, false, 100, 10, true, 0, 4);
    add(Reader::DahFima, false, 240, 40, false, 0, 50); // a failure's time is not a detection's
    add(Reader::DahFima, true, 240, 40, true, 2, 9);
    add(Reader::Aruco, false, 250, 45, false, 0, 1);
    const auto rows = table1(samples, 50);
    ASSERT_EQ(rows.size(), 2U);
    EXPECT_EQ(rows[0].reader, Reader::DahFima);
    EXPECT_EQ(rows[0].clean.images, 3);
    EXPECT_NEAR(*rows[0].clean.rate(), 2.0 / 3, 1e-12);
    EXPECT_NEAR(*rows[0].clean.meanMs(), 3, 1e-12);
    EXPECT_NEAR(*rows[0].clean.medianMs(), 3, 1e-12);
    EXPECT_NEAR(*rows[0].occluded.rate(), 1, 1e-12);
    EXPECT_EQ(rows[0].occluded.wrong, 2);
    EXPECT_EQ(rows[0].occluded.wrong_images, 1);
    EXPECT_EQ(*rows[1].clean.rate(), 0);
    EXPECT_FALSE(rows[1].clean.meanMs()); // no detection: no time
    EXPECT_FALSE(rows[1].occluded.rate());
    const auto bins = binRates(samples, Reader::DahFima, false, BinBy::Distance, evenEdges(50, 250, 4));
    ASSERT_EQ(bins.size(), 4U);
    EXPECT_EQ(bins[0].cell.images, 1);
    EXPECT_EQ(bins[1].cell.images, 1);
    EXPECT_EQ(bins[3].cell.images, 1);
    EXPECT_EQ(bins[3].cell.found, 0);
    const auto last = binRates(samples, Reader::Aruco, false, BinBy::ViewAngle, evenEdges(0, 45, 9));
    EXPECT_EQ(last.back().cell.images, 1); // the upper edge belongs to the last bin
}

Table1Row rowOf(Reader reader, int clean_found, int clean_images, int occl_found, int occl_images, int wrong = 0) {
    Table1Row r;
    r.reader = reader;
    r.clean.images = clean_images;
    r.clean.found = clean_found;
    r.clean.wrong = wrong;
    r.occluded.images = occl_images;
    r.occluded.found = occl_found;
    return r;
}

// The goal: the DAH leads every other marker in both columns; a column that both read in full is a
// tie at 100%, told apart from being behind.
TEST(EvalMetrics, GoalVerdictTellsATieAt100PercentFromBeingBehind) {
    const std::vector<Table1Row> ahead{rowOf(Reader::DahFima, 100, 100, 994, 1000),
                                       rowOf(Reader::Aruco, 99, 100, 985, 1000),
                                       rowOf(Reader::DataMatrixBox, 98, 100, 145, 1000)};
    const GoalVerdict a = goalVerdict(ahead);
    EXPECT_TRUE(a.met());
    EXPECT_TRUE(a.behind.empty());
    EXPECT_TRUE(a.tied_at_full.empty());

    auto tie = ahead;
    tie[2].clean.found = 100; // the boxed Data Matrix reads every clean view too
    const GoalVerdict t = goalVerdict(tie);
    EXPECT_FALSE(t.met());
    EXPECT_TRUE(t.rates_met);
    EXPECT_TRUE(t.behind.empty());
    EXPECT_EQ(t.tied_at_full, std::vector<std::string>{readerTitle(Reader::DataMatrixBox)});

    auto behind = ahead;
    behind[0].clean.found = 99; // 99% against ArUco's 99%: level, not at 100%: behind
    const GoalVerdict b = goalVerdict(behind);
    EXPECT_FALSE(b.met());
    EXPECT_FALSE(b.rates_met); // 99% < 99.5%
    EXPECT_EQ(b.behind, std::vector<std::string>{readerTitle(Reader::Aruco)});

    auto occluded_behind = tie;
    occluded_behind[1].occluded.found = 996; // ArUco ahead under occlusion
    const GoalVerdict o = goalVerdict(occluded_behind);
    EXPECT_EQ(o.behind, std::vector<std::string>{readerTitle(Reader::Aruco)});
    EXPECT_EQ(o.tied_at_full, std::vector<std::string>{readerTitle(Reader::DataMatrixBox)});

    auto wrong = ahead;
    wrong[0].clean.wrong = 1;
    EXPECT_FALSE(goalVerdict(wrong).rates_met);
    EXPECT_FALSE(goalVerdict(wrong).met());
    EXPECT_FALSE(goalVerdict({rowOf(Reader::Aruco, 1, 1, 0, 0)}).has_dah);
    // The paper's rule is the DAH too: never a rival.
    auto with_paper = ahead;
    with_paper.push_back(rowOf(Reader::DahPaper, 100, 100, 738, 1000));
    EXPECT_TRUE(goalVerdict(with_paper).met());
}

TEST(EvalReport, AxesTickAtRoundValues) {
    EXPECT_EQ(niceTicks(-21.2, 16.4), (std::vector<double>{-20, -15, -10, -5, 0, 5, 10, 15}));
    EXPECT_EQ(niceTicks(-35, 35), (std::vector<double>{-30, -20, -10, 0, 10, 20, 30}));
    EXPECT_EQ(niceTicks(-1.5, 1.5), (std::vector<double>{-1.5, -1, -0.5, 0, 0.5, 1, 1.5}));
    const std::vector<double> unit = niceTicks(0, 1);
    ASSERT_EQ(unit.size(), 6U);
    EXPECT_DOUBLE_EQ(unit[1], 0.2);
    EXPECT_DOUBLE_EQ(unit.back(), 1.0);
    EXPECT_EQ(niceTicks(3, 27), (std::vector<double>{5, 10, 15, 20, 25}));
    EXPECT_TRUE(niceTicks(1, 1).empty());
    EXPECT_TRUE(niceTicks(2, 1).empty());
    EXPECT_TRUE(niceTicks(0, std::nan("")).empty());
    EXPECT_TRUE(niceTicks(1e30, 1e30 + 1e11).empty()); // 1e19 steps from zero: no grid, no overflow
    // A plot's grid: every label a round number.
    const std::string svg = boxPlotSvg("t", "mm", {{"a", "#000", {-21.2, 0, 16.4}}});
    EXPECT_NE(svg.find(">-20</text>"), std::string::npos) << svg;
    EXPECT_NE(svg.find(">10</text>"), std::string::npos);
    EXPECT_EQ(svg.find(">16.4</text>"), std::string::npos);
}

TEST(EvalReport, TablesSayNaWhereThePaperIsSilent) {
    std::vector<Sample> samples(2);
    samples[0].reader = Reader::DahPaper;
    samples[0].outcome.found = true;
    samples[1].reader = Reader::Aruco;
    samples[0].distance_mm = samples[1].distance_mm = 100;
    const auto rows = table1(samples, 50);
    const std::string md = table1Markdown(rows);
    EXPECT_NE(md.find("| DAH, paper's rule (DM + ArUco) |"), std::string::npos);
    EXPECT_NE(md.find("97.0%"), std::string::npos); // the paper's clean rate
    EXPECT_NE(md.find("67.3%"), std::string::npos); // and occluded
    EXPECT_NE(md.find("| ArUco (tag36h10) | 1 of 2320 ids"), std::string::npos);
    EXPECT_NE(md.find("n/a"), std::string::npos);
    const std::string csv = table1Csv(rows);
    EXPECT_EQ(std::count(csv.begin(), csv.end(), '\n'), 3);
    EXPECT_NE(csv.find("dah-paper,"), std::string::npos);
    const std::string svg = rateVsDistanceSvg(samples, 50, 250);
    EXPECT_EQ(svg.rfind("<svg", 0), 0U);
    EXPECT_NE(svg.find("<polyline"), std::string::npos);
    EXPECT_NE(svg.find("</svg>"), std::string::npos);
}

// A small run end to end: the dataset written with its truth, then reused with the same readings;
// a folder made with other settings or with a damaged truth file is refused.
TEST(EvalTable1, WritesThenReusesTheDataset) {
    testing::TempDir dir;
    Table1Options o;
    o.spec = smallSpec();
    o.dataset_dir = dir.folder() / "ds";
    o.registry_size = 100;
    std::size_t calls = 0;
    o.progress = [&calls](std::size_t, std::size_t) { ++calls; };
    auto first = runTable1(o);
    ASSERT_TRUE(first) << first.error().message;
    EXPECT_FALSE(first->reused);
    EXPECT_EQ(calls, first->views.size());
    EXPECT_TRUE(std::filesystem::exists(o.dataset_dir / kDatasetFile));
    EXPECT_TRUE(std::filesystem::exists(o.dataset_dir / "clean/dah/cage/0000.png"));
    EXPECT_TRUE(std::filesystem::exists(o.dataset_dir / "occluded/dmbox/00001.json"));
    EXPECT_EQ(first->rows.size(), 5U);
    for (const auto& r : first->rows)
        EXPECT_EQ(r.clean.wrong + r.occluded.wrong, 0) << readerKey(r.reader);

    auto second = runTable1(o);
    ASSERT_TRUE(second) << second.error().message;
    EXPECT_TRUE(second->reused);
    ASSERT_EQ(second->samples.size(), first->samples.size());
    for (std::size_t i = 0; i < first->samples.size(); ++i)
        EXPECT_EQ(second->samples[i].outcome.found, first->samples[i].outcome.found) << first->samples[i].file;

    Table1Options other = o;
    other.spec.seed = 99;
    auto refused = runTable1(other);
    ASSERT_FALSE(refused);
    EXPECT_NE(refused.error().message.find("other settings"), std::string::npos);

    std::ofstream(o.dataset_dir / "clean/aruco/lines/0000.json") << "{\"file\": 3}";
    auto damaged = runTable1(o);
    ASSERT_FALSE(damaged);
    EXPECT_NE(damaged.error().message.find("clean/aruco/lines/0000.json"), std::string::npos);
}

} // namespace
} // namespace fima::eval
