// The no-read images' HTTP API (docs/http-api.md "No-read images") through a real socket: the
// list, each frame's PNG (with and without the overlay), thumbnail and JSON, the downloads, bad
// names and ids, the camera checked, a viewer reads and cannot clear, an admin clears.
#include <gtest/gtest.h>

#include <boost/asio/executor_work_guard.hpp>
#include <opencv2/imgcodecs.hpp>

#include "server/pipeline/no_read_buffer.hpp"
#include "server/store/store.hpp"
#include "tests/support/sanitizers.hpp"
#include "tests/support/store_test_support.hpp"
#include "tests/web/web_api_rig.hpp"
#include "tests/web/web_test_client.hpp"
#include "web/authenticator.hpp"
#include "web/http_server.hpp"
#include "web/router.hpp"
#include "web/web_api.hpp"

using fima::server::FrameResult;
using fima::server::FrameState;
using fima::server::Store;
using fima::server::testing::TempDir;
using fima::web::testing::WebClient;
using nlohmann::json;
namespace web = fima::web;
namespace server = fima::server;

namespace {

using fima::web::testing::kPassword;

cv::Mat decode(const std::string& bytes, int flags = cv::IMREAD_UNCHANGED) {
    if (bytes.empty()) return {};
    return cv::imdecode(cv::Mat(1, static_cast<int>(bytes.size()), CV_8U, const_cast<char*>(bytes.data())), flags);
}

class NoReadsApiTest : public fima::web::testing::WebApiRig {
  protected:
    NoReadsApiTest() { admin_at_start_ = false; }
    void SetUp() override {
#if FIMA_TEST_TSAN
        cv::setNumThreads(0); // OpenCV's parallel_for_ (the overlay's drawing): see test_web_api.cpp
#endif
        WebApiRig::SetUp();
    }
    void beforeApi() override {
        server::NoReadOptions no;
        no.cameras = {"front", "rear"};
        buffer_ = std::make_unique<server::NoReadBuffer>(no);
        no_reads_ = buffer_.get();
        server_options_.read_timeout = std::chrono::milliseconds(500);
        server_options_.header_timeout = std::chrono::milliseconds(500);
    }
    void configure(web::WebBackend& b) override {
        b.bus = &bus_;
        b.stream = "front";
        b.cameras = {"front", "rear"};
    }

    WebClient viewer(WebClient& admin) {
        EXPECT_EQ(admin.post("/api/users", {{"user", "op"}, {"password", "viewer-pass"}, {"role", "viewer"}}).status,
                  201);
        WebClient v = client();
        EXPECT_EQ(v.post("/api/auth/login", {{"user", "op"}, {"password", "viewer-pass"}}).status, 200);
        return v;
    }

    // A no-read of camera `camera` with one ArUco found, offered to the buffer directly.
    void noRead(std::uint64_t seq, std::int64_t ms, int camera = 1) {
        FrameResult r;
        r.stream = camera == 1 ? "front" : "rear";
        r.camera_number = camera;
        r.sequence = seq;
        r.state = FrameState::NoRead;
        r.frame.capture_time = server::SteadyClock::time_point(std::chrono::milliseconds(1000 + ms));
        r.frame.gray = cv::Mat(90, 160, CV_8UC1, cv::Scalar(static_cast<int>(seq * 10 % 256)));
        r.detection.arucos.resize(1);
        r.detection.arucos[0].id = 3;
        r.detection.arucos[0].corners = {cv::Point2f(10, 10), cv::Point2f(50, 10), cv::Point2f(50, 50),
                                         cv::Point2f(10, 50)};
        ASSERT_TRUE(buffer_->offer(r));
    }

    std::unique_ptr<server::NoReadBuffer> buffer_;
};

} // namespace

TEST_F(NoReadsApiTest, ListsEachCamerasFramesNewestFirst) {
    WebClient a = admin();
    noRead(5, 0);
    noRead(6, 2000);
    noRead(70, 0, 2);
    const auto list = a.get("/api/noreads");
    ASSERT_EQ(list.status, 200) << list.body;
    const json j = list.json();
    EXPECT_EQ(j["camera"], 1);
    EXPECT_EQ(j["enabled"], true);
    EXPECT_EQ(j["capacity"], 20);
    EXPECT_EQ(j["recorded"], false);
    ASSERT_EQ(j["frames"].size(), 2U);
    EXPECT_EQ(j["frames"][0]["sequence"], 6);
    EXPECT_EQ(j["frames"][1]["sequence"], 5);
    EXPECT_EQ(j["frames"][0]["reason"], "no_pattern");
    EXPECT_EQ(j["frames"][0]["width"], 160);
    EXPECT_GT(j["frames"][0]["png_bytes"].get<int>(), 0);
    EXPECT_EQ(list.body.find(dir_.path()), std::string::npos); // no path in an answer
    const json rear = a.get("/api/noreads?camera=2").json();
    ASSERT_EQ(rear["frames"].size(), 1U);
    EXPECT_EQ(rear["frames"][0]["sequence"], 70);
    EXPECT_EQ(a.get("/api/noreads?camera=3").status, 400);
    EXPECT_EQ(a.get("/api/noreads?camera=x").status, 400);
    EXPECT_EQ(client().get("/api/noreads").status, 401);
}

TEST_F(NoReadsApiTest, ServesTheImageTheOverlayTheThumbnailAndTheJson) {
    WebClient a = admin();
    noRead(5, 0);
    const auto id = std::to_string(a.get("/api/noreads").json()["frames"][0]["id"].get<std::uint64_t>());
    const auto png = a.get("/api/noreads/" + id + ".png");
    ASSERT_EQ(png.status, 200) << png.body;
    EXPECT_EQ(png.message[boost::beast::http::field::content_type], "image/png");
    const cv::Mat gray = decode(png.body);
    ASSERT_FALSE(gray.empty());
    EXPECT_EQ(gray.channels(), 1);
    EXPECT_EQ(gray.cols, 160);
    EXPECT_EQ(gray.at<unsigned char>(80, 80), 50); // the frame as it was

    const cv::Mat drawn = decode(a.get("/api/noreads/" + id + ".png?overlay=1").body);
    ASSERT_FALSE(drawn.empty());
    EXPECT_EQ(drawn.channels(), 3);
    EXPECT_EQ(drawn.cols, 160);
    // The ArUco's outline is drawn where it was found (its left edge at x = 10).
    const cv::Vec3b edge = drawn.at<cv::Vec3b>(30, 10);
    EXPECT_FALSE(edge[0] == edge[1] && edge[1] == edge[2]) << "no colour on the outline";

    const auto thumb = a.get("/api/noreads/" + id + ".jpg");
    ASSERT_EQ(thumb.status, 200);
    EXPECT_EQ(thumb.message[boost::beast::http::field::content_type], "image/jpeg");
    EXPECT_FALSE(decode(thumb.body).empty());

    const auto meta = a.get("/api/noreads/" + id + ".json");
    ASSERT_EQ(meta.status, 200);
    EXPECT_EQ(meta.json()["sequence"], 5);
    EXPECT_EQ(meta.json()["found"]["arucos"][0]["id"], 3);

    const auto download = a.get("/api/noreads/" + id + ".png?download=1");
    ASSERT_EQ(download.status, 200);
    const std::string disposition(download.message[boost::beast::http::field::content_disposition]);
    EXPECT_NE(disposition.find("attachment"), std::string::npos);
    EXPECT_NE(disposition.find(".png"), std::string::npos);
    const auto json_download = a.get("/api/noreads/" + id + ".json?download=1");
    EXPECT_NE(std::string(json_download.message[boost::beast::http::field::content_disposition]).find(".json"),
              std::string::npos);
}

TEST_F(NoReadsApiTest, RefusesBadNamesAndUnknownIds) {
    WebClient a = admin();
    noRead(5, 0);
    EXPECT_EQ(a.get("/api/noreads/999.png").status, 404);
    EXPECT_EQ(a.get("/api/noreads/0.json").status, 404);
    for (const char* bad : {"abc.png", "1.gif", "1", ".png", "-1.png", "1.png.png", "12345678901234567890.png"}) {
        const auto r = a.get(std::string("/api/noreads/") + bad);
        EXPECT_EQ(r.status, 400) << bad;
        // The same fixed words for each, never the name sent back.
        EXPECT_EQ(r.error(), "a no-read image is named <id>.png, <id>.json or <id>.jpg (the id from GET /api/noreads)")
            << bad;
    }
    const auto id = std::to_string(a.get("/api/noreads").json()["frames"][0]["id"].get<std::uint64_t>());
    EXPECT_EQ(a.get("/api/noreads/" + id + ".png?overlay=yes").status, 400);
    EXPECT_EQ(a.get("/api/noreads/" + id + "/x.png").status, 404);
}

TEST_F(NoReadsApiTest, AViewerReadsButCannotClear) {
    WebClient a = admin();
    WebClient v = viewer(a);
    noRead(5, 0);
    noRead(6, 0, 2);
    const auto list = v.get("/api/noreads");
    ASSERT_EQ(list.status, 200);
    const auto id = std::to_string(list.json()["frames"][0]["id"].get<std::uint64_t>());
    EXPECT_EQ(v.get("/api/noreads/" + id + ".png").status, 200);
    EXPECT_EQ(v.del("/api/noreads").status, 403);
    EXPECT_EQ(buffer_->list(1).size(), 1U);

    WebClient no_csrf = a;
    no_csrf.send_csrf = false;
    EXPECT_EQ(no_csrf.del("/api/noreads").status, 403);
    const auto cleared = a.del("/api/noreads?camera=1");
    ASSERT_EQ(cleared.status, 200) << cleared.body;
    EXPECT_EQ(cleared.json()["removed"], 1);
    EXPECT_TRUE(buffer_->list(1).empty());
    EXPECT_EQ(buffer_->list(2).size(), 1U); // the other camera's stay
    EXPECT_EQ(a.get("/api/noreads/" + id + ".png").status, 404);
    EXPECT_EQ(a.del("/api/noreads?camera=9").status, 400);
}
