// The live view's per-viewer choices (web/live_view.hpp): the query's rules (width, fps, roi), the
// encoding each request resolves to, the bound on distinct encodings, the crop at native pixels,
// and the broadcaster sharing one message among viewers that ask alike.
#include <gtest/gtest.h>

#include <chrono>
#include <condition_variable>
#include <mutex>
#include <set>
#include <thread>

#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>

#include "server/pipeline/result_bus.hpp"
#include "tests/web/live_view_message.hpp"
#include "web/http_server.hpp"
#include "web/live_view.hpp"

namespace web = fima::web;
using json = nlohmann::json;

namespace {

using Query = std::map<std::string, std::string, std::less<>>;

using fima::web::testing::liveMeta;
using fima::web::testing::liveMetaSize;

cv::Mat liveJpeg(const std::string& message) {
    const std::size_t len = liveMetaSize(message);
    const std::vector<unsigned char> bytes(message.begin() + static_cast<std::ptrdiff_t>(4 + len), message.end());
    return cv::imdecode(bytes, cv::IMREAD_GRAYSCALE);
}

// A frame whose every pixel says where it is: a crop shows which part of the frame it is.
cv::Mat gradient(int width, int height) {
    cv::Mat m(height, width, CV_8UC1);
    for (int y = 0; y < height; ++y) {
        for (int x = 0; x < width; ++x)
            m.at<unsigned char>(y, x) = static_cast<unsigned char>((x / 8 + y / 4) % 256);
    }
    return m;
}

web::LiveEncoding enc(int x, int y, int w, int h, int width) { return {cv::Rect(x, y, w, h), width}; }

} // namespace

TEST(LiveViewQuery, WidthIsOneOfTheOfferedOrFull) {
    EXPECT_EQ(*web::parseLiveWidth(nullptr), 0);
    const std::string full = "full";
    EXPECT_EQ(*web::parseLiveWidth(&full), web::kFullWidth);
    for (const int w : web::kLiveWidths) {
        const std::string t = std::to_string(w);
        EXPECT_EQ(*web::parseLiveWidth(&t), w);
    }
    for (const std::string bad : {"", "641", "0", "-640", "640.0", " 640", "FULL", "99999", "640px", "1e3"}) {
        const auto r = web::parseLiveWidth(&bad);
        ASSERT_FALSE(r) << bad;
        EXPECT_NE(r.error().message.find("width must be 320, 480, 640"), std::string::npos) << r.error().message;
    }
}

TEST(LiveViewQuery, FpsIsAWholeNumberUpTo30) {
    EXPECT_EQ(*web::parseLiveFps(nullptr), 0);
    for (const std::string good : {"1", "10", "30", "05"})
        EXPECT_TRUE(web::parseLiveFps(&good)) << good;
    for (const std::string bad : {"0", "31", "100", "-1", "+5", "2.5", "", "ten"}) {
        const auto r = web::parseLiveFps(&bad);
        ASSERT_FALSE(r) << bad;
        EXPECT_EQ(r.error().message, "fps must be a whole number 1 to 30");
    }
}

TEST(LiveViewQuery, RoiIsFourWholeNumbersWithASizeOfAtLeast16) {
    EXPECT_FALSE(web::parseLiveRoi(nullptr)->has_value());
    const std::string good = "10,20,100,50";
    EXPECT_EQ(**web::parseLiveRoi(&good), cv::Rect(10, 20, 100, 50));
    for (const std::string bad : {"10,20,100", "10,20,100,50,1", "1,2,15,100", "1,2,100,15", "-1,0,16,16", ",,,",
                                  "0,0,16385,16", "16385,0,16,16", "1,2,3a,4", "1 ,2,30,40", "0x10,0,16,16", ""}) {
        const auto r = web::parseLiveRoi(&bad);
        ASSERT_FALSE(r) << bad;
        EXPECT_EQ(r.error().message.rfind("roi must be x,y,w,h in camera pixels", 0), 0U) << r.error().message;
        EXPECT_EQ(r.error().message.find(bad.empty() ? "\x01" : bad), std::string::npos); // not echoed
    }
}

TEST(LiveViewQuery, TheWholeQueryTakesItsFourParametersOnly) {
    const auto r = web::parseLiveViewQuery({{"camera", "2"}, {"width", "full"}, {"fps", "5"}, {"roi", "0,0,64,32"}}, 2);
    ASSERT_TRUE(r) << r.error().message;
    EXPECT_EQ(r->camera, 2);
    EXPECT_EQ(r->width, web::kFullWidth);
    EXPECT_EQ(r->fps, 5);
    EXPECT_EQ(*r->roi, cv::Rect(0, 0, 64, 32));
    const auto none = web::parseLiveViewQuery({}, 1);
    ASSERT_TRUE(none);
    EXPECT_EQ(none->camera, 1);
    EXPECT_EQ(none->width, 0);
    EXPECT_EQ(none->fps, 0);
    EXPECT_FALSE(none->roi);
    EXPECT_EQ(web::parseLiveViewQuery({{"zoom", "2"}}, 1).error().message,
              "the live view takes camera, width, fps and roi only");
    EXPECT_EQ(web::parseLiveViewQuery({{"camera", "3"}}, 2).error().message, "no camera 3 (1 to 2)");
    EXPECT_FALSE(web::parseLiveViewQuery({{"fps", "60"}}, 1));
}

TEST(LiveViewQuery, ABadParameterIs400BeforeTheUpgrade) {
    for (const char* target : {"/api/live?width=700", "/api/live?fps=0", "/api/live?roi=1,2,3", "/api/live?camera=2",
                               "/api/live?what=1", "/api/live?width=%zz"}) {
        const auto r = web::liveViewCamera(target, 1);
        const auto* refusal = std::get_if<web::Response>(&r);
        ASSERT_NE(refusal, nullptr) << target;
        EXPECT_EQ(refusal->result_int(), 400) << target;
    }
    const auto ok = web::liveViewCamera("/api/live?camera=2&width=1280&fps=30&roi=0,0,640,360", 2);
    ASSERT_TRUE(std::holds_alternative<int>(ok));
    EXPECT_EQ(std::get<int>(ok), 2);
}

TEST(LiveViewEncoding, ARequestResolvesToARegionInsideTheFrameAndAWidthAtMostItsOwn) {
    const cv::Size frame(1280, 720);
    web::LiveViewOptions o;
    o.stream_width = 640;
    web::LiveViewRequest r;
    EXPECT_EQ(web::resolveEncoding(r, frame, o), enc(0, 0, 1280, 720, 640)); // the default
    r.width = web::kFullWidth;
    EXPECT_EQ(web::resolveEncoding(r, frame, o), enc(0, 0, 1280, 720, 1280));
    r.width = 1920; // wider than the camera: its own
    EXPECT_EQ(web::resolveEncoding(r, frame, o), enc(0, 0, 1280, 720, 1280));
    r.width = 640;
    r.roi = cv::Rect(100, 200, 160, 90); // zoomed: native pixels
    EXPECT_EQ(web::resolveEncoding(r, frame, o), enc(100, 200, 160, 90, 160));
    r.roi = cv::Rect(0, 0, 960, 540); // a region wider than the width asked: scaled to it
    EXPECT_EQ(web::resolveEncoding(r, frame, o), enc(0, 0, 960, 540, 640));
    r.roi = cv::Rect(1200, 700, 400, 400); // partly outside: clipped
    EXPECT_EQ(web::resolveEncoding(r, frame, o), enc(1200, 700, 80, 20, 80));
    r.roi = cv::Rect(1270, 0, 100, 100); // what is left is under 16 px: the whole frame
    EXPECT_EQ(web::resolveEncoding(r, frame, o), enc(0, 0, 1280, 720, 640));
    r.roi = cv::Rect(5000, 5000, 100, 100); // outside
    EXPECT_EQ(web::resolveEncoding(r, frame, o), enc(0, 0, 1280, 720, 640));
}

TEST(LiveViewEncoding, AtMostMaxDistinctEncodingsTheMostAskedKept) {
    const auto whole640 = enc(0, 0, 1280, 720, 640);
    const auto whole1280 = enc(0, 0, 1280, 720, 1280);
    const auto zoomA = enc(100, 100, 200, 100, 200);
    const auto zoomA2 = enc(110, 100, 200, 100, 200); // nearly zoomA
    const auto zoomB = enc(900, 500, 200, 100, 200);
    const auto whole960 = enc(0, 0, 1280, 720, 960);
    // Within the bound: as asked.
    const std::vector<web::LiveEncoding> few{whole640, zoomA, whole640};
    EXPECT_EQ(web::boundEncodings(few, 3), few);

    const std::vector<web::LiveEncoding> many{whole640, whole1280, zoomA, zoomA2, zoomB, whole640, zoomB, whole960};
    const auto given = web::boundEncodings(many, 3);
    ASSERT_EQ(given.size(), many.size());
    std::set<std::tuple<int, int, int, int, int>> distinct;
    for (const auto& e : given)
        distinct.insert({e.roi.x, e.roi.y, e.roi.width, e.roi.height, e.width});
    EXPECT_EQ(distinct.size(), 3U);
    // Kept: whole640 and zoomB (two viewers each), then whole1280 (the first asked of the rest).
    EXPECT_EQ(given[0], whole640);
    EXPECT_EQ(given[1], whole1280);
    EXPECT_EQ(given[4], zoomB);
    EXPECT_EQ(given[5], whole640);
    // The others get the nearest kept: a region of the left part the whole frame (it shows that
    // region; the region far right does not), at native pixels as asked; 960 px wide the nearer width.
    EXPECT_EQ(given[2], whole1280);
    EXPECT_EQ(given[3], whole1280);
    EXPECT_EQ(given[7], whole1280);
    const std::vector<web::LiveEncoding> small{whole640, whole640, zoomB, zoomB, enc(0, 0, 640, 360, 320)};
    EXPECT_EQ(web::boundEncodings(small, 2)[4], whole640); // a quarter at half size: the whole at half
    // One at most: everyone the same.
    for (const auto& e : web::boundEncodings(many, 1))
        EXPECT_EQ(e, whole640);
}

TEST(LiveViewEncoding, ARegionIsCroppedBeforeScalingAndSentAtNativePixels) {
    const cv::Mat frame = gradient(1280, 720);
    const auto crop = web::encodeLiveImage(frame, enc(400, 200, 128, 64, 128), 95);
    EXPECT_EQ(crop.width, 128);
    EXPECT_EQ(crop.height, 64);
    EXPECT_GE(crop.encode_ms, 0.0);
    const cv::Mat decoded = cv::imdecode(crop.jpeg, cv::IMREAD_GRAYSCALE);
    ASSERT_EQ(decoded.size(), cv::Size(128, 64));
    cv::Mat diff;
    cv::absdiff(decoded, frame(cv::Rect(400, 200, 128, 64)), diff);
    EXPECT_LT(cv::mean(diff)[0], 3.0); // the very pixels of that region (JPEG's rounding aside)

    const auto scaled = web::encodeLiveImage(frame, enc(0, 0, 1280, 720, 640), 75);
    EXPECT_EQ(scaled.width, 640);
    EXPECT_EQ(scaled.height, 360);
    const auto none = web::encodeLiveImage(cv::Mat(), enc(0, 0, 1280, 720, 640), 75);
    EXPECT_TRUE(none.jpeg.empty());
    EXPECT_EQ(none.width, 0);
}

TEST(LiveViewEncoding, CostsAreAveragedBySizeAndTheOldestSizeForgotten) {
    std::vector<web::LiveEncodingCost> costs;
    web::addEncodingCost(costs, 640, 360, 50.0, 20000); // the first: the set-up's cost, forgotten
    web::addEncodingCost(costs, 640, 360, 2.0, 20000);
    web::addEncodingCost(costs, 640, 360, 4.0, 40000);
    ASSERT_EQ(costs.size(), 1U);
    EXPECT_DOUBLE_EQ(costs[0].encode_ms, 3.0);
    EXPECT_DOUBLE_EQ(costs[0].bytes, 30000);
    EXPECT_EQ(costs[0].samples, 3U);
    web::addEncodingCost(costs, 1280, 720, 8.0, 80000, 2);
    web::addEncodingCost(costs, 320, 180, 1.0, 9000, 2);
    ASSERT_EQ(costs.size(), 2U);
    EXPECT_EQ(costs[0].jpeg_width, 1280);
    EXPECT_EQ(costs[1].jpeg_width, 320);
}

TEST(LiveViewEncoding, TheMessageSaysWhichRegionTheJpegShows) {
    fima::server::FrameResult r;
    r.frame.gray = gradient(1280, 720);
    const auto e = enc(100, 50, 64, 32, 64);
    const auto image = web::encodeLiveImage(r.frame.gray, e, 75);
    const std::string message = web::LiveView::compose(r, image, e, {{"max_fps", 10}});
    const json meta = liveMeta(message);
    EXPECT_EQ(meta["image"]["roi"], json::array({100, 50, 64, 32}));
    EXPECT_EQ(meta["image"]["width"], 1280);
    EXPECT_EQ(meta["image"]["jpeg_width"], 64);
    EXPECT_EQ(meta["encoding"]["max_fps"], 10);
    EXPECT_EQ(meta["encoding"]["jpeg_bytes"], image.jpeg.size());
    EXPECT_TRUE(meta["encoding"]["encode_ms"].is_number());
    EXPECT_EQ(liveJpeg(message).size(), cv::Size(64, 32));
    // The default message: the whole frame.
    EXPECT_EQ(liveMeta(web::LiveView::encode(r, {}))["image"]["roi"], json::array({0, 0, 1280, 720}));
}

namespace {

// A viewer that keeps what it gets.
class Collector : public web::LiveViewer {
  public:
    void deliver(std::shared_ptr<const std::string> message) override {
        const std::lock_guard lock(mutex_);
        messages_.push_back(std::move(message));
        cv_.notify_all();
    }
    // The first message, waiting for it at most `timeout`.
    std::shared_ptr<const std::string> first(std::chrono::milliseconds timeout) {
        std::unique_lock lock(mutex_);
        cv_.wait_for(lock, timeout, [&] { return !messages_.empty(); });
        return messages_.empty() ? nullptr : messages_.front();
    }

  private:
    std::mutex mutex_;
    std::condition_variable cv_;
    std::vector<std::shared_ptr<const std::string>> messages_;
};

} // namespace

TEST(LiveViewBroadcast, ViewersAskingAlikeShareOneMessageAndOneFrameMakesAtMostTheBound) {
    fima::server::ResultBus bus;
    web::LiveView live(bus, web::LiveViewOptions{});
    live.start();
    // Six viewers: two alike at full size, four zoomed on four different regions.
    std::vector<std::shared_ptr<Collector>> viewers;
    for (int i = 0; i < 6; ++i) {
        auto v = std::make_shared<Collector>();
        web::LiveViewRequest r;
        if (i < 2) {
            r.width = web::kFullWidth;
        } else {
            r.roi = cv::Rect(200 * (i - 2), 100, 128, 64);
        }
        live.addViewer(v, r);
        viewers.push_back(v);
    }
    auto result = std::make_shared<fima::server::FrameResult>();
    result->stream = "sim";
    result->frame.gray = gradient(1280, 720);
    bus.onResult(result);
    std::vector<std::shared_ptr<const std::string>> got;
    for (const auto& v : viewers) {
        got.push_back(v->first(std::chrono::seconds(10)));
        ASSERT_NE(got.back(), nullptr);
    }
    live.stop();
    EXPECT_EQ(got[0], got[1]); // the very same message, encoded once
    EXPECT_EQ(liveMeta(*got[0])["image"]["jpeg_width"], 1280);
    std::set<const std::string*> distinct;
    for (const auto& m : got)
        distinct.insert(m.get());
    EXPECT_EQ(distinct.size(), web::kMaxLiveEncodings);
    EXPECT_EQ(live.stats().messages, web::kMaxLiveEncodings);
    // The first zoomed viewer's region is kept (the first asked among the single ones), at native pixels.
    const json zoomed = liveMeta(*got[2]);
    EXPECT_EQ(zoomed["image"]["roi"], json::array({0, 100, 128, 64}));
    EXPECT_EQ(zoomed["image"]["jpeg_width"], 128);
}
