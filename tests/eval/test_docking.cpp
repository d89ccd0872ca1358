// The machinery of `fima eval docking` (eval/docking.hpp): the station's geometry against the
// docking output, a short docking run through the real renderer, detector and pose estimator,
// the summary's ranges and improvements, and the saved cases that --resume reads back.
#include <gtest/gtest.h>

#include "core/pose/docking.hpp"
#include "eval/docking.hpp"

namespace fima::eval {
namespace {

TEST(EvalDocking, GeometryGivesZeroAtTheDockAndTheOffsetElsewhere) {
    const DockingSpec spec;
    const Planar docked = dockedPose(spec);
    const auto at_dock = pose::dockingOutput(cameraFromPattern(spec, docked), dockingGeometry(spec));
    EXPECT_NEAR(at_dock.x_mm, 0, 1e-9);
    EXPECT_NEAR(at_dock.y_mm, 0, 1e-9);
    EXPECT_NEAR(at_dock.theta_deg, 0, 1e-9);
    EXPECT_NEAR(at_dock.z_mm, 0, 1e-9);
    // Off by (-40, 12) mm and 3° (in the docked frame): the target lies where relativePose says.
    const Planar robot = composePose(docked, {-40, 12, 3});
    const Planar want = relativePose(robot, docked);
    const auto out = pose::dockingOutput(cameraFromPattern(spec, robot), dockingGeometry(spec));
    EXPECT_NEAR(out.x_mm, want.x, 1e-9);
    EXPECT_NEAR(out.y_mm, want.y, 1e-9);
    EXPECT_NEAR(out.theta_deg, want.theta_deg, 1e-9);
    EXPECT_GT(out.x_mm, 30);     // the dock is ahead
    EXPECT_LT(out.theta_deg, 0); // and turned right of the robot's heading
    // The camera sees the pattern ahead, at the docked distance.
    EXPECT_NEAR(cameraFromPattern(spec, docked).translation[2], spec.dock_distance_mm, 1e-9);
}

TEST(EvalDocking, SummaryRangesAndImprovement) {
    std::vector<DockingTrial> t(3);
    t[0].nav_error = {-10, 4, 1};
    t[1].nav_error = {10, -4, -1};
    t[2].nav_error = {0, 0, 0};
    t[0].dock_error = {-1, 2, 0.1};
    t[1].dock_error = {1, -1, -0.1};
    t[2].dock_error = {0, 0, 0};
    t[0].frames = 10;
    t[0].read = 5;
    t[1].docked = true;
    const DockingSummary s = summarise(t);
    EXPECT_DOUBLE_EQ(s.x.nav_range, 20);
    EXPECT_DOUBLE_EQ(s.x.dock_range, 2);
    EXPECT_DOUBLE_EQ(s.x.improvement, 0.9);
    EXPECT_DOUBLE_EQ(s.y.improvement, 1 - 3.0 / 8);
    EXPECT_DOUBLE_EQ(s.theta.improvement, 0.9);
    EXPECT_EQ(s.docked, 1);
    EXPECT_DOUBLE_EQ(s.read_share, 0.5);
}

TEST(EvalDocking, ShortRunDocksOnTheDetectorsPoses) {
    DockingSpec spec;
    spec.trials = 1;
    spec.predock_back_mm = 60;
    spec.timeout_s = 4;
    spec.camera.geometry = {640, 360, 300, 300, 319.5, 179.5}; // a quarter of the rendering
    spec.dock_distance_mm = 100;
    auto trials = runDocking(spec, {10, true});
    ASSERT_TRUE(trials) << trials.error().message;
    ASSERT_EQ(trials->size(), 1U);
    const DockingTrial& t = trials->front();
    SCOPED_TRACE(testing::Message() << "frames " << t.frames << " read " << t.read << " time " << t.time_s << " error "
                                    << t.dock_error.x << " " << t.dock_error.y << " " << t.dock_error.theta_deg);
    EXPECT_GT(t.frames, 5);
    EXPECT_GT(t.read, t.frames / 2);
    EXPECT_TRUE(t.docked);
    EXPECT_LT(std::abs(t.dock_error.x), 3.0);
    EXPECT_LT(std::abs(t.dock_error.y), 3.0);
    EXPECT_LT(std::abs(t.dock_error.theta_deg), 0.5);

    spec.trials = 0;
    EXPECT_FALSE(runDocking(spec, {15, true}));
    spec.trials = 1;
    EXPECT_FALSE(runDocking(spec, {0, true}));
}

// Trials run on several threads give what one thread gives, trial for trial (each draws from the
// seed and its own number alone).
TEST(EvalDocking, TrialsDoNotDependOnTheWorkerCount) {
    DockingSpec spec;
    spec.trials = 3;
    spec.predock_back_mm = 40;
    spec.timeout_s = 2;
    spec.camera.geometry = {640, 360, 300, 300, 319.5, 179.5};
    spec.dock_distance_mm = 100;
    spec.workers = 1;
    const auto one = runDocking(spec, {10, true});
    spec.workers = 3;
    std::vector<std::size_t> progress;
    const auto three = runDocking(spec, {10, true}, [&](std::size_t done, std::size_t total) {
        EXPECT_EQ(total, 3U);
        progress.push_back(done);
    });
    ASSERT_TRUE(one) << one.error().message;
    ASSERT_TRUE(three) << three.error().message;
    ASSERT_EQ(one->size(), 3U);
    ASSERT_EQ(three->size(), 3U);
    EXPECT_EQ(progress, (std::vector<std::size_t>{1, 2, 3}));
    for (std::size_t i = 0; i < 3; ++i) {
        SCOPED_TRACE(i);
        const DockingTrial &a = (*one)[i], &b = (*three)[i];
        EXPECT_EQ(a.frames, b.frames);
        EXPECT_EQ(a.read, b.read);
        EXPECT_EQ(a.docked, b.docked);
        EXPECT_DOUBLE_EQ(a.nav_error.x, b.nav_error.x);
        EXPECT_DOUBLE_EQ(a.dock_error.x, b.dock_error.x);
        EXPECT_DOUBLE_EQ(a.dock_error.y, b.dock_error.y);
        EXPECT_DOUBLE_EQ(a.dock_error.theta_deg, b.dock_error.theta_deg);
    }
    // The trials differ from one another (each has its own draws).
    EXPECT_NE((*one)[0].nav_error.x, (*one)[1].nav_error.x);
    spec.workers = -1;
    EXPECT_FALSE(runDocking(spec, {10, true}));
}

// `fima eval docking --resume`: a saved case reads back exactly, with the CRC of the program that
// saved it, and only under its own settings.
TEST(EvalDocking, SavedCaseReadsBackExactlyUnderItsOwnKeyOnly) {
    std::vector<DockingTrial> t(2);
    t[0].nav_error = {16.875250496279534, -0.1 / 3, 1e-300};
    t[0].dock_error = {-0.87989673226081777, 0.019477009506307239, -0.24222385784510717};
    t[0].frames = 57;
    t[0].read = 56;
    t[0].time_s = 3.74;
    t[0].docked = true;
    t[1].nav_error = {-2, 3, -4};
    t[1].frames = 720;
    t[1].time_s = 12;
    const DockingSpec spec;
    const std::string key = caseKey(spec, {60, true});
    EXPECT_NE(key, caseKey(spec, {60, false}));
    EXPECT_NE(key, caseKey(spec, {30, true}));
    DockingSpec other = spec;
    other.seed = 7;
    EXPECT_NE(key, caseKey(other, {60, true}));
    other = spec;
    other.camera.visible = true;
    EXPECT_NE(key, caseKey(other, {60, true}));
    other = spec;
    other.trials = 499;
    EXPECT_NE(key, caseKey(other, {60, true}));

    const std::string text = caseTrialsText(key, 0x1234abcdU, t);
    const auto back = parseCaseTrials(text, key, 2);
    ASSERT_TRUE(back) << back.error().message;
    EXPECT_EQ(back->program_crc32, 0x1234abcdU); // the build that saved it, for the caller to judge
    ASSERT_EQ(back->trials.size(), 2U);
    for (std::size_t i = 0; i < 2; ++i) {
        const DockingTrial &a = t[i], &b = back->trials[i];
        EXPECT_EQ(a.nav_error.x, b.nav_error.x); // bit for bit, not approximately
        EXPECT_EQ(a.nav_error.y, b.nav_error.y);
        EXPECT_EQ(a.nav_error.theta_deg, b.nav_error.theta_deg);
        EXPECT_EQ(a.dock_error.x, b.dock_error.x);
        EXPECT_EQ(a.dock_error.y, b.dock_error.y);
        EXPECT_EQ(a.dock_error.theta_deg, b.dock_error.theta_deg);
        EXPECT_EQ(a.frames, b.frames);
        EXPECT_EQ(a.read, b.read);
        EXPECT_EQ(a.time_s, b.time_s);
        EXPECT_EQ(a.docked, b.docked);
    }
    EXPECT_FALSE(parseCaseTrials(text, caseKey(spec, {60, false}), 2));     // other settings
    EXPECT_FALSE(parseCaseTrials(text, key, 3));                            // fewer trials than asked
    EXPECT_FALSE(parseCaseTrials(text.substr(0, text.size() - 5), key, 2)); // a line cut short
    EXPECT_FALSE(parseCaseTrials("", key, 0));
    std::string bad_crc = text;
    bad_crc[text.find("1234abcd")] = 'g';
    EXPECT_FALSE(parseCaseTrials(bad_crc, key, 2));                     // the program's CRC not hexadecimal
    EXPECT_FALSE(parseCaseTrials(text.substr(text.find(' ')), key, 2)); // no magic
}

TEST(EvalDocking, SavedCaseWithABadLineIsRefused) {
    const DockingSpec spec;
    const std::string key = caseKey(spec, {15, true});
    const std::string head = caseTrialsText(key, 1, {});
    const std::string good = "1,2,3,4,5,6,10,9,2.5,1";
    ASSERT_TRUE(parseCaseTrials(head + good + "\n", key, 1));
    for (const std::string bad : {"1,2,3,4,5,6,10,11,2.5,1",  // more frames read than rendered
                                  "1,2,3,4,5,6,10,9,2.5,2",   // docked neither 0 nor 1
                                  "1,2,3,4,5,6,-1,0,2.5,1",   // negative frames
                                  "1,2,3,4,5,nan,10,9,2.5,1", // not finite
                                  "1,2,3,4,5,6,10,9,-2.5,1",  // negative time
                                  "1,2,3,4,5,6,10,9,2.5",     // a field missing
                                  "1,2,3,4,5,6,10,9,2.5,1,0", // one too many
                                  "1,2,3,4,5,6,10,9,2.5,1 ",  // trailing space
                                  ",1,2,3,4,5,6,10,9,2.5,1",  // leading comma
                                  "1,,3,4,5,6,10,9,2.5,1",    // empty field
                                  "1,2,3,4,5,6,10.5,9,2.5,1", // frames not whole
                                  "x,2,3,4,5,6,10,9,2.5,1"}) {
        SCOPED_TRACE(bad);
        const auto r = parseCaseTrials(head + bad + "\n", key, 1);
        ASSERT_FALSE(r);
        EXPECT_NE(r.error().message.find("line 2"), std::string::npos) << r.error().message;
    }
}

} // namespace
} // namespace fima::eval
