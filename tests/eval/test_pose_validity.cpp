// `fima eval pose` (eval/pose_validity.hpp) in small: dark, noisy and worn views posed by the
// server's pose stage. Under the reader's rule no valid pose is further than 5 mm or 3 degrees
// from the truth and the infrared camera loses no valid pose; with the rule off the same dark
// views give wrong valid poses (so the run can tell the two apart).
#include <gtest/gtest.h>

#include "eval/pose_validity.hpp"

using namespace fima;
using eval::Lighting;

namespace {

const eval::PoseValidityRow* row(const std::vector<eval::PoseValidityRow>& rows, Lighting l, bool sequence) {
    for (const auto& r : rows)
        if (r.lighting == l && r.sequence == sequence) return &r;
    return nullptr;
}

} // namespace

TEST(PoseValidity, NoValidPoseIsWrongUnderTheReadersRule) {
    eval::PoseValiditySpec spec;
    spec.sequences = 1;
    spec.frames_per_sequence = 40;
    spec.single_views = 15;
    const auto run = eval::runPoseValidity(spec);
    ASSERT_TRUE(run.ok()) << run.error().message;
    ASSERT_EQ(run->rows.size(), 2 * eval::kLightings.size());
    for (const auto& r : run->rows) {
        EXPECT_EQ(r.wrong, 0) << eval::lightingKey(r.lighting) << (r.sequence ? " approach" : " views");
        EXPECT_EQ(r.wrong_docking, 0) << eval::lightingKey(r.lighting);
        EXPECT_LE(r.max_error_mm, spec.max_error_mm);
        EXPECT_LE(r.max_error_deg, spec.max_error_deg);
    }
    for (const bool sequence : {true, false}) {
        const auto* ir = row(run->rows, Lighting::Infrared, sequence);
        ASSERT_NE(ir, nullptr);
        EXPECT_EQ(ir->valid, ir->frames) << "the infrared camera loses no valid pose";
        EXPECT_EQ(ir->docking_valid, ir->frames);
        EXPECT_EQ(row(run->rows, Lighting::FillLightFailed, sequence)->valid, 0);
        EXPECT_GT(row(run->rows, Lighting::LowContrast, sequence)->valid, 0);
    }
    // Every frame has its sample, with the image measured.
    EXPECT_EQ(run->samples.size(), eval::kLightings.size() * (40 + 15));
    for (const auto& s : run->samples)
        EXPECT_GT(s.quality.noise, 0);
    const std::string md = eval::poseValidityMarkdown(run->rows, spec);
    EXPECT_NE(md.find("| visible-lights-off, approaches | 40 |"), std::string::npos) << md;
    const std::string csv = eval::poseSamplesCsv(run->samples);
    EXPECT_EQ(std::count(csv.begin(), csv.end(), '\n'), static_cast<long>(run->samples.size()) + 1);
}

TEST(PoseValidity, WithTheRuleOffTheDarkViewsGiveWrongValidPoses) {
    eval::PoseValiditySpec spec;
    spec.sequences = 1;
    spec.frames_per_sequence = 40;
    spec.single_views = 15;
    spec.lightings = {Lighting::VisibleLightsOff};
    spec.poser = eval::ruleOff();
    const auto run = eval::runPoseValidity(spec);
    ASSERT_TRUE(run.ok());
    int wrong = 0;
    for (const auto& r : run->rows)
        wrong += r.wrong;
    EXPECT_GT(wrong, 0);
}

TEST(PoseValidity, RefusesBadSettings) {
    eval::PoseValiditySpec spec;
    spec.sequences = spec.single_views = 0;
    EXPECT_FALSE(eval::validate(spec).ok());
    spec = {};
    spec.lightings.clear();
    EXPECT_FALSE(eval::validate(spec).ok());
    spec = {};
    spec.max_error_mm = 0;
    EXPECT_FALSE(eval::validate(spec).ok());
    EXPECT_EQ(eval::lightingFromKey("heavy-noise"), Lighting::HeavyNoise);
    EXPECT_FALSE(eval::lightingFromKey("dusk").has_value());
}
