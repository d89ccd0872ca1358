#include <gtest/gtest.h>

#include <atomic>
#include <thread>

#include "server/pipeline/result_bus.hpp"

using namespace fima::server;
using namespace std::chrono_literals;

namespace {
ResultPtr result(const std::string& stream, std::uint64_t seq, int camera = 1) {
    auto r = std::make_shared<FrameResult>();
    r->stream = stream;
    r->sequence = seq;
    r->camera_number = camera;
    return r;
}
} // namespace

TEST(ResultBus, KeepsTheLatestPerStream) {
    ResultBus bus;
    EXPECT_EQ(bus.latest("cam0"), nullptr);
    bus.onResult(result("cam0", 1));
    bus.onResult(result("cam1", 7));
    bus.onResult(result("cam0", 2));
    EXPECT_EQ(bus.latest("cam0")->sequence, 2U);
    EXPECT_EQ(bus.latest("cam1")->sequence, 7U);
    EXPECT_EQ(bus.published(), 3U);
}

TEST(ResultBus, ASlowSubscriberLosesItsOwnOldestOnly) {
    ResultBus bus;
    auto slow = bus.subscribe(4);
    auto fast = bus.subscribe(100);
    for (std::uint64_t i = 0; i < 50; ++i)
        bus.onResult(result("cam0", i));
    EXPECT_EQ(slow->queued(), 4U);
    EXPECT_EQ(slow->dropped(), 46U);
    EXPECT_EQ(slow->tryPop()->sequence, 46U); // the newest four survive, in order
    EXPECT_EQ(fast->queued(), 50U);
    EXPECT_EQ(fast->dropped(), 0U);
    for (std::uint64_t i = 0; i < 50; ++i)
        EXPECT_EQ(fast->tryPop()->sequence, i);
    EXPECT_EQ(fast->tryPop(), nullptr);
    EXPECT_EQ(fast->delivered(), 50U);
}

TEST(ResultBus, ASubscriberGetsItsCamerasOnly) {
    ResultBus bus;
    auto every = bus.subscribe(16);
    auto second = bus.subscribe(16, {}, Pixels::Keep, CameraSet::only(2));
    auto first_and_third =
        bus.subscribe(16, {}, Pixels::Drop, CameraSet::fromBits(CameraSet::only(1).bits() | CameraSet::only(3).bits()));
    for (int camera = 1; camera <= 3; ++camera)
        for (std::uint64_t i = 0; i < 3; ++i)
            bus.onResult(result("cam" + std::to_string(camera), i, camera));
    EXPECT_EQ(every->queued(), 9U);
    EXPECT_EQ(second->queued(), 3U);
    while (auto r = second->tryPop())
        EXPECT_EQ(r->camera_number, 2);
    EXPECT_EQ(first_and_third->queued(), 6U);
    while (auto r = first_and_third->tryPop())
        EXPECT_NE(r->camera_number, 2);
    EXPECT_EQ(second->dropped(), 0U); // results of other cameras are not losses
    EXPECT_FALSE(CameraSet::only(0).contains(0));
    EXPECT_TRUE(CameraSet::only(kMaxCameras + 1).empty());
    EXPECT_TRUE(CameraSet::all().contains(kMaxCameras));
    EXPECT_FALSE(CameraSet::all().contains(kMaxCameras + 1));
}

TEST(ResultBus, SubscribersThatDropPixelsQueueNoImage) {
    ResultBus bus;
    auto viewer = bus.subscribe(8);
    auto plc = bus.subscribe(8, {}, Pixels::Drop);
    auto amr = bus.subscribe(8, {}, Pixels::Drop);
    auto r = std::make_shared<FrameResult>();
    r->stream = "cam0";
    r->sequence = 5;
    r->frame.source_sequence = 9;
    r->frame.gray = cv::Mat(720, 1280, CV_8UC1, cv::Scalar(7));
    r->detection.patterns.emplace_back().payload = "ST-042";
    const cv::Mat pixels = r->frame.gray;
    bus.onResult(r);
    r.reset();
    const ResultPtr seen_by_viewer = viewer->tryPop();
    const ResultPtr seen_by_plc = plc->tryPop();
    const ResultPtr seen_by_amr = amr->tryPop();
    // The viewer sees the frame's own pixels; the others a copy without them, one for both, with
    // everything else of the result.
    EXPECT_EQ(seen_by_viewer->frame.gray.data, pixels.data);
    EXPECT_TRUE(seen_by_plc->frame.gray.empty());
    EXPECT_EQ(seen_by_plc, seen_by_amr);
    EXPECT_EQ(seen_by_plc->sequence, 5U);
    EXPECT_EQ(seen_by_plc->frame.source_sequence, 9U);
    ASSERT_EQ(seen_by_plc->detection.patterns.size(), 1U);
    EXPECT_EQ(seen_by_plc->detection.patterns[0].payload, "ST-042");
    // The queued copy holds no reference to the image: only `pixels` and the original result (the
    // viewer's, which is also the bus's latest) do.
    EXPECT_EQ(pixels.u->refcount, 2);
}

TEST(ResultBus, ClosedOrReleasedSubscriptionsAreForgotten) {
    ResultBus bus;
    auto a = bus.subscribe(8);
    {
        auto b = bus.subscribe(8);
        EXPECT_EQ(bus.subscribers(), 2U);
    }
    EXPECT_EQ(bus.subscribers(), 1U);
    a->close();
    bus.onResult(result("cam0", 1));
    EXPECT_EQ(bus.subscribers(), 0U);
    EXPECT_EQ(a->pop(10ms), nullptr);
}

TEST(ResultBus, PopWaitsAndNotifyIsCalled) {
    ResultBus bus;
    std::atomic<int> notified{0};
    auto s = bus.subscribe(8, [&] { ++notified; });
    std::thread publisher([&] {
        std::this_thread::sleep_for(20ms);
        bus.onResult(result("cam0", 5));
    });
    const auto r = s->pop(5s);
    publisher.join();
    ASSERT_NE(r, nullptr);
    EXPECT_EQ(r->sequence, 5U);
    EXPECT_EQ(notified.load(), 1);
}

TEST(ResultBus, ManyPublishersAndConsumers) {
    ResultBus bus;
    std::vector<std::shared_ptr<Subscription>> subs;
    subs.reserve(8);
    for (int i = 0; i < 8; ++i)
        subs.push_back(bus.subscribe(10000));
    std::vector<std::thread> pubs;
    pubs.reserve(4);
    for (int p = 0; p < 4; ++p) {
        pubs.emplace_back([&bus, p] {
            for (std::uint64_t i = 0; i < 500; ++i)
                bus.onResult(result("cam" + std::to_string(p), i));
        });
    }
    for (auto& t : pubs)
        t.join();
    for (const auto& s : subs) {
        EXPECT_EQ(s->queued(), 2000U);
        std::map<std::string, std::uint64_t> next;
        while (auto r = s->tryPop()) {
            EXPECT_EQ(r->sequence, next[r->stream]++); // each stream's order is kept
        }
    }
}
