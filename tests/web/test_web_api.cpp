// The web UI's HTTP API against the running server (docs/http-api.md): a Beast client talks to
// an HttpServer on a free port, over a real store in a temporary folder and a result bus the test
// publishes to. Every endpoint, and what must be refused: bodies too large (413), malformed JSON
// (400 with a message), unknown paths and ".." (404), writes without login (401), without admin
// (403), without the right CSRF token (403), repeated failed logins (429).
#include <gtest/gtest.h>

#include <atomic>
#include <map>
#include <mutex>
#include <set>
#include <thread>
#include <tuple>
#include <vector>

#include <spdlog/sinks/ringbuffer_sink.h>
#include <spdlog/spdlog.h>

#include <boost/asio/executor_work_guard.hpp>
#include <boost/beast/websocket.hpp>
#include <opencv2/calib3d.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "server/camera/simulated_camera.hpp"
#include "server/camera/v4l2_camera.hpp"
#include "server/light/capture_control.hpp"
#include "server/store/sqlite.hpp"
#include "server/store/store.hpp"
#include "tests/server/fake_v4l2_device.hpp"
#include "tests/support/board_views.hpp"
#include "tests/support/image_bytes.hpp"
#include "tests/support/sanitizers.hpp"
#include "tests/support/store_test_support.hpp"
#include "tests/support/strings.hpp"
#include "tests/web/live_view_message.hpp"
#include "tests/web/web_test_client.hpp"
#include "web/authenticator.hpp"
#include "web/http_server.hpp"
#include "web/live_view.hpp"
#include "web/password_hash.hpp"
#include "web/router.hpp"
#include "web/web_api.hpp"

using fima::server::EventLevel;
using fima::server::FrameResult;
using fima::server::SettingMap;
using fima::server::Store;
using fima::server::testing::sampleCalibration;
using fima::server::testing::TempDir;
using fima::web::testing::Reply;
using fima::web::testing::WebClient;
using nlohmann::json;
namespace web = fima::web;
namespace websocket = boost::beast::websocket;

namespace {

using fima::web::testing::kPassword;

using fima::web::testing::liveMeta;
using fima::web::testing::liveMetaSize;

class WebApiTest : public ::testing::Test {
  protected:
    void SetUp() override {
#if FIMA_TEST_TSAN
        // OpenCV's parallel_for_ (TBB workers, inside the calibration wizard's board detection)
        // synchronises inside uninstrumented libraries, where ThreadSanitizer sees only races:
        // under it, OpenCV runs on the calling thread.
        cv::setNumThreads(0);
#endif
        auto opened = Store::open(dir_.file("fima.db"));
        ASSERT_TRUE(opened) << opened.error().message;
        store_ = std::move(*opened);
        web::AuthOptions ao;
        ao.pbkdf2_iterations = 1000; // the tests log in often; the default's cost is tested alone
        ao.backoff_base = std::chrono::milliseconds(400);
        auth_ = std::make_unique<web::Authenticator>(*store_, ao);
        web::LiveViewOptions lo;
        lo.stream_fps = 30;
        lo.stream_width = 320;
        live_ = std::make_unique<web::LiveView>(bus_, lo, cameras_);
        web::WebBackend b;
        b.store = store_.get();
        b.bus = &bus_;
        b.stream = cameras_.empty() ? "sim" : cameras_.front();
        b.cameras = cameras_;
        b.live = live_.get();
        b.version = "test";
        b.status = [] { return json{{"fps", 60.0}}; };
        b.apply_settings = [this](int camera, const SettingMap& changed) {
            const std::lock_guard lock(applied_mutex_);
            for (const auto& [k, v] : changed)
                applied_[camera][k] = v;
            if (control_ != nullptr) problems_ = control_->apply(changed);
        };
        b.change_camera_format = [this](int camera, int width, int height, double fps) -> fima::Expected<std::string> {
            const std::lock_guard lock(applied_mutex_);
            ++format_calls_;
            format_cameras_.push_back(camera);
            if (!format_hook_) return std::string();
            return format_hook_(width, height, fps);
        };
        b.calibration_changed = [this](int camera) {
            const std::lock_guard lock(applied_mutex_);
            calibration_cameras_.push_back(camera);
            ++calibration_changes_;
        };
        api_ = std::make_unique<web::WebApi>(std::move(b), *auth_);
        router_ = std::make_unique<web::Router>(*auth_);
        api_->addRoutes(*router_);
        web::HttpServerOptions so;
        so.read_timeout = std::chrono::milliseconds(500);
        so.header_timeout = std::chrono::milliseconds(500);
        so.viewer_queue = 2;
        so.websocket_idle_timeout = websocket_idle_timeout_;
        server_ = std::make_unique<web::HttpServer>(
            io_, *router_, live_.get(), boost::asio::ip::tcp::endpoint(boost::asio::ip::make_address("127.0.0.1"), 0),
            so);
        ASSERT_TRUE(server_->start());
        live_->start();
        io_thread_ = std::thread([this] { io_.run(); });
    }

    void TearDown() override {
        stopPublishing();
        if (server_) server_->stop();
        if (live_) live_->stop();
        work_.reset();
        io_.stop();
        if (io_thread_.joinable()) io_thread_.join();
    }

    WebClient client() const { return WebClient(server_->localEndpoint().port()); }

    std::chrono::milliseconds websocket_idle_timeout_{60'000}; // a derived fixture sets it before SetUp
    // The cameras' names, camera 1 first (a derived fixture sets them before SetUp); empty: one, "sim".
    std::vector<std::string> cameras_;

    // The live view's WebSocket with viewer v's session.
    static void connectLive(websocket::stream<boost::asio::ip::tcp::socket>& ws, WebClient& v,
                            const std::string& target = "/api/live") {
        ws.next_layer().connect({boost::asio::ip::make_address("127.0.0.1"), v.port()});
        const std::string cookie = "fima_session=" + v.cookie("fima_session");
        ws.set_option(websocket::stream_base::decorator(
            [cookie](websocket::request_type& req) { req.set(boost::beast::http::field::cookie, cookie); }));
        ws.handshake("127.0.0.1", target);
    }

    // Reads one live-view message and, with `ack`, acknowledges it as the page does; the message.
    static std::string readLiveMessage(websocket::stream<boost::asio::ip::tcp::socket>& ws, bool ack) {
        boost::beast::flat_buffer buffer;
        ws.read(buffer);
        if (ack) ws.write(boost::asio::buffer(std::string_view("ack")));
        return boost::beast::buffers_to_string(buffer.data());
    }
    // The same; its frame's sequence number.
    static std::uint64_t readLive(websocket::stream<boost::asio::ip::tcp::socket>& ws, bool ack) {
        return liveMeta(readLiveMessage(ws, ack)).value("sequence", std::uint64_t{0});
    }

    // A client logged in as the first admin (set up on first use).
    WebClient admin() {
        WebClient c = client();
        if (!admin_ready_) {
            EXPECT_EQ(
                c.post("/api/auth/setup", {{"user", "admin"}, {"password", kPassword}, {"code", auth_->setupCode()}})
                    .status,
                201);
            admin_ready_ = true;
        } else {
            EXPECT_EQ(c.post("/api/auth/login", {{"user", "admin"}, {"password", kPassword}}).status, 200);
        }
        return c;
    }

    WebClient viewer() {
        WebClient a = admin();
        EXPECT_EQ(a.post("/api/users", {{"user", "op"}, {"password", "viewer-pass"}, {"role", "viewer"}}).status, 201);
        WebClient v = client();
        EXPECT_EQ(v.post("/api/auth/login", {{"user", "op"}, {"password", "viewer-pass"}}).status, 200);
        return v;
    }

    // A result of camera `camera` (its stream the camera's name).
    void publish(const cv::Mat& gray, std::uint64_t sequence, int camera = 1) {
        auto r = std::make_shared<FrameResult>();
        r->stream = cameras_.empty() ? "sim" : cameras_.at(static_cast<std::size_t>(camera - 1));
        r->camera_number = camera;
        r->sequence = sequence;
        r->frame.source_id = "sim";
        r->frame.gray = gray;
        r->frame.capture_time = std::chrono::steady_clock::now();
        r->detect_start = r->detect_end = r->emitted = r->frame.capture_time;
        bus_.onResult(r);
    }

    // Publishes `gray` every `period` on a thread until stopPublishing(); the longest onResult call.
    void startPublishing(const cv::Mat& gray, std::chrono::milliseconds period) {
        startPublishing(std::vector<cv::Mat>{gray}, period);
    }
    // The same for cameras 1..grays.size(), camera k's frame grays[k - 1], one after the other.
    void startPublishing(const std::vector<cv::Mat>& grays, std::chrono::milliseconds period) {
        publishing_ = true;
        publisher_ = std::thread([this, grays, period] {
            std::uint64_t seq = 0;
            while (publishing_) {
                const auto t0 = std::chrono::steady_clock::now();
                ++seq;
                for (std::size_t k = 0; k < grays.size(); ++k)
                    publish(grays[k], seq, static_cast<int>(k + 1));
                const auto took = std::chrono::steady_clock::now() - t0;
                longest_publish_us_ = std::max<std::int64_t>(
                    longest_publish_us_, std::chrono::duration_cast<std::chrono::microseconds>(took).count());
                std::this_thread::sleep_for(period);
            }
        });
    }
    void stopPublishing() {
        publishing_ = false;
        if (publisher_.joinable()) publisher_.join();
    }

    // The value the service was last told to apply live for `key` on camera `camera`, or null.
    json appliedSetting(const std::string& key, int camera = 1) {
        const std::lock_guard lock(applied_mutex_);
        const auto& values = applied_[camera];
        const auto it = values.find(key);
        return it != values.end() ? it->second : json();
    }
    // The cameras the format hook and the calibration hook were called for, in order.
    std::vector<int> formatCameras() {
        const std::lock_guard lock(applied_mutex_);
        return format_cameras_;
    }
    std::vector<int> calibrationCameras() {
        const std::lock_guard lock(applied_mutex_);
        return calibration_cameras_;
    }

    TempDir dir_;
    std::unique_ptr<Store> store_;
    fima::server::ResultBus bus_;
    std::unique_ptr<web::Authenticator> auth_;
    std::unique_ptr<web::LiveView> live_;
    std::unique_ptr<web::WebApi> api_;
    std::unique_ptr<web::Router> router_;
    boost::asio::io_context io_;
    boost::asio::executor_work_guard<boost::asio::io_context::executor_type> work_{io_.get_executor()};
    std::unique_ptr<web::HttpServer> server_;
    std::thread io_thread_;
    std::thread publisher_;
    std::atomic<bool> publishing_{false};
    std::atomic<std::int64_t> longest_publish_us_{0};
    bool admin_ready_ = false;
    std::mutex applied_mutex_;
    std::map<int, SettingMap> applied_;               // by camera
    fima::server::CaptureControl* control_ = nullptr; // guarded by applied_mutex_: settings go on to it
    std::vector<std::string> problems_;
    // The service's camera format hook (guarded by applied_mutex_), how often it was called, and
    // how often the calibration hook was.
    std::function<fima::Expected<std::string>(int, int, double)> format_hook_;
    int format_calls_ = 0;
    std::vector<int> format_cameras_;      // guarded by applied_mutex_
    std::vector<int> calibration_cameras_; // guarded by applied_mutex_
    std::atomic<int> calibration_changes_{0};
};

using fima::testing::contains;

std::string setCookieHeaders(const Reply& r) {
    std::string out;
    const auto [first, last] = r.message.equal_range(boost::beast::http::field::set_cookie);
    for (auto it = first; it != last; ++it)
        out += std::string(it->value()) + "\n";
    return out;
}

} // namespace

TEST(WebPasswordHash, DefaultCostHashesVerifyAndRefuseOthers) {
    const std::string h = web::hashPassword("s3cret-pass");
    EXPECT_EQ(h.rfind("pbkdf2-sha256$200000$", 0), 0U) << h;
    EXPECT_TRUE(web::verifyPassword("s3cret-pass", h));
    EXPECT_FALSE(web::verifyPassword("s3cret-pasS", h));
    EXPECT_NE(web::hashPassword("s3cret-pass", 1000), web::hashPassword("s3cret-pass", 1000)); // salted
    EXPECT_FALSE(web::verifyPassword("x", "pbkdf2-sha256$1000$$"));
    EXPECT_FALSE(web::verifyPassword("x", "plain"));
    EXPECT_FALSE(web::verifyPassword("x", "pbkdf2-sha256$0$c2FsdA$aGFzaA"));
    EXPECT_EQ(web::randomToken().size(), 43U);
    EXPECT_EQ(web::sha256Hex("abc"), "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad");
}

TEST_F(WebApiTest, FirstRunSetsUpTheAdminOnceThenLoginGivesStrictCookies) {
    WebClient c = client();
    auto state = c.get("/api/auth/state");
    ASSERT_EQ(state.status, 200);
    EXPECT_TRUE(state.json()["setup_required"].get<bool>());
    EXPECT_EQ(c.get("/api/status").status, 401);

    // The one-time code of this start is needed: without it, or with another, nothing is set up.
    const std::string code = auth_->setupCode();
    ASSERT_EQ(code.size(), 9U) << code;
    auto no_code = c.post("/api/auth/setup", {{"user", "admin"}, {"password", kPassword}});
    EXPECT_EQ(no_code.status, 403) << no_code.body;
    EXPECT_TRUE(contains(no_code.error(), "setup code")) << no_code.body;
    EXPECT_EQ(c.post("/api/auth/setup", {{"user", "admin"}, {"password", kPassword}, {"code", "AAAA-AAAA"}}).status,
              403);
    EXPECT_TRUE(c.get("/api/auth/state").json()["setup_required"].get<bool>());

    auto weak = c.post("/api/auth/setup", {{"user", "admin"}, {"password", "short"}, {"code", code}});
    EXPECT_EQ(weak.status, 400);
    EXPECT_TRUE(contains(weak.error(), "at least 8")) << weak.body;
    EXPECT_EQ(c.post("/api/auth/setup", {{"user", "bad name"}, {"password", kPassword}, {"code", code}}).status, 400);

    auto setup = c.post("/api/auth/setup", {{"user", "admin"}, {"password", kPassword}, {"code", code}});
    ASSERT_EQ(setup.status, 201) << setup.body;
    const std::string cookies = setCookieHeaders(setup);
    EXPECT_TRUE(contains(cookies, "fima_session=")) << cookies;
    EXPECT_TRUE(contains(cookies, "HttpOnly")) << cookies;
    EXPECT_TRUE(contains(cookies, "SameSite=Strict")) << cookies;
    EXPECT_EQ(setup.json()["csrf_token"], c.cookie("fima_csrf"));
    // The password is stored hashed only.
    auto user = store_->user("admin");
    ASSERT_TRUE(user && user->has_value());
    EXPECT_FALSE(contains((*user)->password_hash, kPassword));

    WebClient other = client();
    EXPECT_EQ(other.post("/api/auth/setup", {{"user", "intruder"}, {"password", kPassword}, {"code", code}}).status,
              409);
    EXPECT_TRUE(auth_->setupCode().empty());
    EXPECT_EQ(other.post("/api/auth/login", {{"user", "admin"}, {"password", "wrong password"}}).status, 401);
    auto login = other.post("/api/auth/login", {{"user", "admin"}, {"password", kPassword}});
    ASSERT_EQ(login.status, 200) << login.body;
    EXPECT_EQ(login.json()["role"], "admin");
    EXPECT_EQ(other.get("/api/status").status, 200);
    auto me = other.get("/api/auth/state").json();
    EXPECT_TRUE(me["logged_in"].get<bool>());
    EXPECT_FALSE(me["setup_required"].get<bool>());

    ASSERT_EQ(other.post("/api/auth/logout", json::object()).status, 200);
    EXPECT_EQ(other.get("/api/status").status, 401);
    other.setCookie("fima_session", "forged-token");
    EXPECT_EQ(other.get("/api/status").status, 401);
}

TEST_F(WebApiTest, RepeatedFailedLoginsAreSlowedDown) {
    WebClient a = admin();
    WebClient c = client();
    const json wrong{{"user", "admin"}, {"password", "not the password"}};
    for (int i = 0; i < 4; ++i)
        EXPECT_EQ(c.post("/api/auth/login", wrong).status, 401) << i;
    // The fourth failure started a block: even the right password waits.
    auto blocked = c.post("/api/auth/login", {{"user", "admin"}, {"password", kPassword}});
    EXPECT_EQ(blocked.status, 429) << blocked.body;
    EXPECT_FALSE(blocked.message[boost::beast::http::field::retry_after].empty());
    EXPECT_TRUE(contains(blocked.error(), "try again")) << blocked.body;
    std::this_thread::sleep_for(std::chrono::milliseconds(450));
    EXPECT_EQ(c.post("/api/auth/login", {{"user", "admin"}, {"password", kPassword}}).status, 200);
}

TEST_F(WebApiTest, ViewersWatchOnlyAdminsChangeAndEveryWriteNeedsTheCsrfToken) {
    WebClient v = viewer();
    EXPECT_EQ(v.get("/api/settings").status, 200);
    EXPECT_EQ(v.get("/api/markers").status, 200);
    EXPECT_EQ(v.put("/api/settings", {{"camera.fps", 30}}).status, 403);
    EXPECT_EQ(v.post("/api/markers", {{"payload", "ST-1"}}).status, 403);
    EXPECT_EQ(v.get("/api/config/backup").status, 403);
    EXPECT_EQ(v.get("/api/users").status, 403);

    WebClient anonymous = client();
    EXPECT_EQ(anonymous.put("/api/settings", {{"camera.fps", 30}}).status, 401);
    EXPECT_EQ(anonymous.del("/api/markers/ST-1").status, 401);
    EXPECT_EQ(anonymous.get("/api/events").status, 401);

    WebClient a = admin();
    a.send_csrf = false;
    auto no_token = a.put("/api/settings", {{"camera.fps", 30}});
    EXPECT_EQ(no_token.status, 403);
    EXPECT_TRUE(contains(no_token.error(), "CSRF")) << no_token.body;
    auto wrong_token = a.request(boost::beast::http::verb::put, "/api/settings", R"({"camera.fps": 30})",
                                 "application/json", {{"X-CSRF-Token", "not-it"}});
    EXPECT_EQ(wrong_token.status, 403);
    a.send_csrf = true;
    auto cross_site = a.request(boost::beast::http::verb::put, "/api/settings", R"({"camera.fps": 30})",
                                "application/json", {{"Origin", "http://evil.example"}});
    EXPECT_EQ(cross_site.status, 403);
    EXPECT_EQ(*store_->setting(fima::server::setting::kCameraFps), 60); // nothing above changed it
    EXPECT_EQ(a.put("/api/settings", {{"camera.fps", 30}}).status, 200);
    EXPECT_EQ(*store_->setting(fima::server::setting::kCameraFps), 30);
    // A login form posted from another site cannot be JSON without a preflight.
    WebClient form = client();
    EXPECT_EQ(form.request(boost::beast::http::verb::post, "/api/auth/login", "user=admin&password=x",
                           "application/x-www-form-urlencoded")
                  .status,
              415);
}

TEST_F(WebApiTest, UsersAreManagedByAdmins) {
    WebClient a = admin();
    ASSERT_EQ(a.post("/api/users", {{"user", "op"}, {"password", "viewer-pass"}, {"role", "viewer"}}).status, 201);
    EXPECT_EQ(a.post("/api/users", {{"user", "op"}, {"password", "viewer-pass"}, {"role", "viewer"}}).status, 400);
    EXPECT_EQ(a.post("/api/users", {{"user", "x"}, {"password", "viewer-pass"}, {"role", "root"}}).status, 400);
    auto list = a.get("/api/users").json();
    ASSERT_EQ(list["users"].size(), 2U);
    EXPECT_FALSE(contains(list.dump(), "pbkdf2")); // hashes never leave the store
    ASSERT_EQ(a.put("/api/users/op/password", {{"password", "another-pass"}}).status, 200);
    WebClient op = client();
    EXPECT_EQ(op.post("/api/auth/login", {{"user", "op"}, {"password", "another-pass"}}).status, 200);
    ASSERT_EQ(a.del("/api/users/op").status, 200);
    EXPECT_EQ(op.get("/api/status").status, 401);     // its session went with it
    EXPECT_EQ(a.del("/api/users/admin").status, 400); // the last admin stays
}

// Any user changes their own password, proving the current one (a viewer included); a wrong
// current one changes nothing and counts toward the login back-off.
TEST_F(WebApiTest, AUserChangesTheirOwnPasswordWithTheCurrentOne) {
    WebClient a = admin();
    ASSERT_EQ(a.post("/api/users", {{"user", "op"}, {"password", "viewer-pass"}, {"role", "viewer"}}).status, 201);
    WebClient op = client();
    ASSERT_EQ(op.post("/api/auth/login", {{"user", "op"}, {"password", "viewer-pass"}}).status, 200);
    auto wrong = op.put("/api/auth/password", {{"current", "not-it"}, {"password", "new-viewer-pass"}});
    EXPECT_EQ(wrong.status, 403);
    EXPECT_TRUE(contains(wrong.error(), "the current password is wrong")) << wrong.body;
    EXPECT_EQ(op.put("/api/auth/password", {{"current", "viewer-pass"}, {"password", "short"}}).status, 400);
    EXPECT_EQ(op.put("/api/auth/password", {{"password", "new-viewer-pass"}}).status, 400); // no current one
    EXPECT_EQ(client().put("/api/auth/password", {{"current", "viewer-pass"}, {"password", "new-viewer-pass"}}).status,
              401); // not logged in
    WebClient old_login = client();
    EXPECT_EQ(old_login.post("/api/auth/login", {{"user", "op"}, {"password", "viewer-pass"}}).status, 200)
        << "nothing refused changed it";
    ASSERT_EQ(op.put("/api/auth/password", {{"current", "viewer-pass"}, {"password", "new-viewer-pass"}}).status, 200);
    EXPECT_EQ(client().post("/api/auth/login", {{"user", "op"}, {"password", "viewer-pass"}}).status, 401);
    EXPECT_EQ(client().post("/api/auth/login", {{"user", "op"}, {"password", "new-viewer-pass"}}).status, 200);
    // The audit trail has both.
    const auto events = store_->events({});
    ASSERT_TRUE(events.ok());
    std::string all;
    for (const auto& e : *events)
        all += e.message + "\n";
    EXPECT_TRUE(contains(all, "'op' changed their own password")) << all;
    EXPECT_TRUE(contains(all, "'op' gave a wrong current password"));
}

TEST_F(WebApiTest, SettingsAreListedValidatedStoredAndAppliedLive) {
    WebClient a = admin();
    auto list = a.get("/api/settings");
    ASSERT_EQ(list.status, 200);
    bool found = false;
    const json body = list.json();
    for (const auto& s : body["settings"]) {
        if (s["key"] != "camera.exposure_us") continue;
        found = true;
        EXPECT_EQ(s["value"], 2000);
        EXPECT_EQ(s["applies"], "live");
        EXPECT_EQ(s["min"], 10);
        EXPECT_EQ(s["label"], "Exposure time");
        EXPECT_EQ(s["group"], "camera");
        EXPECT_EQ(s["group_label"], "Camera");
    }
    EXPECT_TRUE(found);
    // When each applies is the schema's: the validity rule and the docking geometry apply live (the
    // service reloads them from the next frame: it said "restart" for them before), the ports at
    // the next start.
    for (const auto& s : body["settings"]) {
        const std::string key = s["key"];
        const bool live = key.starts_with("pose.") || key.starts_with("docking.") || key == "log.level";
        const bool restart = key.ends_with(".port") || key.ends_with(".bind") || key == "camera.device" ||
                             key.starts_with("detector.") || key == "light.driver";
        if (live || restart) { EXPECT_EQ(s["applies"], live ? "live" : "restart") << key; }
    }

    auto set = a.put("/api/settings", {{"camera.exposure_us", 1500}, {"light.brightness_percent", 60}});
    ASSERT_EQ(set.status, 200) << set.body;
    EXPECT_EQ(set.json()["applies"]["camera.exposure_us"], "live");
    EXPECT_EQ(*store_->setting(fima::server::setting::kCameraExposureUs), 1500);
    EXPECT_EQ(appliedSetting("camera.exposure_us"), 1500);
    EXPECT_EQ(appliedSetting("light.brightness_percent"), 60);

    // All or nothing: one bad value and nothing changes; the message names the key and the rule.
    auto bad = a.put("/api/settings", {{"camera.exposure_us", 1700}, {"camera.fps", 500}});
    EXPECT_EQ(bad.status, 400);
    EXPECT_TRUE(contains(bad.error(), "camera.fps")) << bad.body;
    EXPECT_EQ(*store_->setting(fima::server::setting::kCameraExposureUs), 1500);
    EXPECT_EQ(a.put("/api/settings", {{"no.such", 1}}).status, 400);
    EXPECT_EQ(a.put("/api/settings", json::array({1, 2})).status, 400);
    auto malformed = a.request(boost::beast::http::verb::put, "/api/settings", R"({"camera.fps": )");
    EXPECT_EQ(malformed.status, 400);
    EXPECT_TRUE(contains(malformed.error(), "malformed JSON")) << malformed.body;

    ASSERT_EQ(a.del("/api/settings/camera.exposure_us").status, 200);
    EXPECT_EQ(*store_->setting(fima::server::setting::kCameraExposureUs), 2000);
    EXPECT_EQ(a.del("/api/settings/no.such").status, 404);

    // The live view's stream settings reach the broadcaster.
    ASSERT_EQ(a.put("/api/settings", {{"web.stream_width", 480}, {"web.stream_fps", 5}}).status, 200);
    EXPECT_EQ(live_->options().stream_width, 480);
    EXPECT_DOUBLE_EQ(live_->options().stream_fps, 5);
}

TEST_F(WebApiTest, CameraAndLightSettingsReachTheCameraAndTheLight) {
    using namespace fima::server;
    SimulatedCameraOptions so;
    so.paced = false;
    SimulatedLight light;
    SimulatedCamera camera(so, &light);
    ASSERT_TRUE(camera.open());
    CaptureControl control(camera, &light, ExposureControlOptions{});
    ASSERT_TRUE(control.start(fima::server::defaultCaptureSettings()).empty());
    {
        const std::lock_guard lock(applied_mutex_);
        control_ = &control;
    }
    WebClient a = admin();
    const json list = a.get("/api/settings").json();
    const auto mode = std::find_if(list["settings"].begin(), list["settings"].end(),
                                   [](const json& s) { return s["key"] == "camera.exposure_mode"; });
    ASSERT_NE(mode, list["settings"].end());
    EXPECT_EQ((*mode)["value"], "auto");
    EXPECT_EQ((*mode)["allowed"], json::array({"auto", "manual"}));
    EXPECT_EQ((*mode)["applies"], "live");

    auto set = a.put("/api/settings", {{"camera.exposure_mode", "manual"},
                                       {"camera.exposure_us", 1500},
                                       {"camera.gain_db", 6},
                                       {"light.mode", "strobe"},
                                       {"light.strobe_us", 700}});
    ASSERT_EQ(set.status, 200) << set.body;
    for (const char* key : {"camera.exposure_mode", "camera.gain_db", "light.mode", "light.strobe_us"})
        EXPECT_EQ(set.json()["applies"][key], "live") << key;
    {
        const std::lock_guard lock(applied_mutex_);
        EXPECT_TRUE(problems_.empty()) << problems_.front();
    }
    EXPECT_FALSE(control.settings().auto_exposure);
    EXPECT_EQ(*camera.current().exposure_us, 1500.0);
    EXPECT_NEAR(*camera.current().gain_db, 6.0, 1e-9);
    EXPECT_NEAR(*camera.current().gain, 1.995, 0.001);
    EXPECT_TRUE(light.state().strobe);
    EXPECT_EQ(light.state().strobe_width, std::chrono::microseconds(700));
    ASSERT_EQ(a.put("/api/settings", {{"light.mode", "on"}}).status, 200);
    EXPECT_FALSE(light.state().strobe);
    EXPECT_TRUE(light.state().enabled);

    // Bad input: 400 naming the key, nothing stored, nothing applied.
    for (const json& bad :
         {json{{"camera.exposure_mode", "sometimes"}}, json{{"camera.gain_db", 60}}, json{{"light.strobe_us", "long"}},
          json{{"light.mode", "blink"}}, json{{"camera.gain_db", 12}, {"camera.exposure_us", 5}}}) {
        auto r = a.put("/api/settings", bad);
        EXPECT_EQ(r.status, 400) << bad.dump();
        EXPECT_TRUE(contains(r.error(), bad.items().begin().key())) << r.body; // (the one bad key, keys sorted)
    }
    EXPECT_EQ(*store_->setting(fima::server::setting::kCameraExposureMode), "manual");
    EXPECT_DOUBLE_EQ(*store_->setting(fima::server::setting::kCameraGainDb), 6.0);
    EXPECT_EQ(*store_->setting(fima::server::setting::kLightStrobeUs), 700);
    EXPECT_NEAR(*camera.current().gain_db, 6.0, 1e-9);
    EXPECT_FALSE(control.settings().auto_exposure);
    EXPECT_EQ(control.settings().light_mode, LightMode::On);

    // Back to the default (auto) through DELETE: applied too.
    ASSERT_EQ(a.del("/api/settings/camera.exposure_mode").status, 200);
    EXPECT_TRUE(control.settings().auto_exposure);
    const std::lock_guard lock(applied_mutex_);
    control_ = nullptr;
}

// camera.width, camera.height and camera.fps reach the running camera before they are stored
// (here a V4L2 camera on the fake device, as the service's capture thread applies them): taken,
// they are stored and said to apply live; refused by the camera, the answer is 422 with the
// camera's message and nothing is stored; a bad value is 400 and never reaches the camera.
TEST_F(WebApiTest, ACameraFormatAppliesLiveOrIsRefusedWithNothingStored) {
    using namespace fima::server;
    auto device = std::make_shared<fima::server::testing::FakeV4l2State>();
    V4l2Options vo;
    vo.width = 1280;
    vo.height = 720;
    vo.fps = 30;
    V4l2Camera camera(vo, std::make_unique<fima::server::testing::FakeV4l2Device>(device));
    ASSERT_TRUE(camera.open());
    CaptureControl control(camera, nullptr, ExposureControlOptions{});
    CaptureSettings cs = fima::server::defaultCaptureSettings();
    cs.fps = 30;
    static_cast<void>(control.start(cs));
    {
        const std::lock_guard lock(applied_mutex_);
        format_hook_ = [&](int w, int h, double fps) -> fima::Expected<std::string> {
            if (auto s = control.applyFormat(w, h, fps); !s) return s.error();
            return std::string();
        };
    }
    // The device as the hook left it (the hook runs under applied_mutex_ on a web worker).
    const auto seen = [&] {
        const std::lock_guard lock(applied_mutex_);
        return std::tuple{device->width, device->height, device->streaming};
    };
    WebClient a = admin();
    ASSERT_EQ(a.put("/api/settings", {{"camera.fps", 30}}).status, 200);
    auto taken = a.put("/api/settings", {{"camera.width", 640}, {"camera.height", 480}});
    ASSERT_EQ(taken.status, 200) << taken.body;
    EXPECT_EQ(taken.json()["applies"]["camera.width"], "live");
    EXPECT_EQ(seen(), std::tuple(640U, 480U, true));
    EXPECT_EQ(*store_->setting(fima::server::setting::kCameraWidth), 640);

    auto refused = a.put("/api/settings", {{"camera.width", 1920}, {"camera.height", 1080}, {"camera.gain_db", 3}});
    EXPECT_EQ(refused.status, 422) << refused.body;
    EXPECT_TRUE(contains(refused.error(), "cannot capture 1920x1080")) << refused.body;
    EXPECT_EQ(*store_->setting(fima::server::setting::kCameraWidth), 640);
    EXPECT_EQ(*store_->setting(fima::server::setting::kCameraHeight), 480);
    EXPECT_DOUBLE_EQ(*store_->setting(fima::server::setting::kCameraGainDb), 0.0); // all or nothing
    EXPECT_EQ(seen(), std::tuple(640U, 480U, true));
    refused = a.put("/api/settings", {{"camera.fps", 60}}); // the fake's fastest is 30
    EXPECT_EQ(refused.status, 422) << refused.body;
    EXPECT_TRUE(contains(refused.error(), "60 fps")) << refused.body;
    EXPECT_EQ(*store_->setting(fima::server::setting::kCameraFps), 30);

    // A value out of the setting's range: 400, and the camera is not asked.
    int calls = 0;
    {
        const std::lock_guard lock(applied_mutex_);
        calls = format_calls_;
    }
    EXPECT_EQ(a.put("/api/settings", {{"camera.width", 100}}).status, 400);
    EXPECT_EQ(a.put("/api/settings", {{"camera.width", 800}, {"web.port", 5020}}).status, 400); // ports collide
    {
        const std::lock_guard lock(applied_mutex_);
        EXPECT_EQ(format_calls_, calls);
    }
    // Back to the default width through DELETE: through the camera too.
    ASSERT_EQ(a.del("/api/settings/camera.width").status, 200);
    EXPECT_EQ(std::get<0>(seen()), 1280U);
    EXPECT_EQ(*store_->setting(fima::server::setting::kCameraWidth), 1280);

    // A replay keeps its size: the change is stored and the answer says so.
    {
        const std::lock_guard lock(applied_mutex_);
        format_hook_ = [](int, int, double) -> fima::Expected<std::string> {
            return std::string("the camera is a replay: it keeps its recorded frame size");
        };
    }
    auto noted = a.put("/api/settings", {{"camera.width", 800}});
    ASSERT_EQ(noted.status, 200) << noted.body;
    EXPECT_TRUE(contains(noted.json()["note"].get<std::string>(), "replay")) << noted.body;
    // The same format again does not ask the camera.
    {
        const std::lock_guard lock(applied_mutex_);
        calls = format_calls_;
    }
    ASSERT_EQ(a.put("/api/settings", {{"camera.width", 800}}).status, 200);
    const std::lock_guard lock(applied_mutex_);
    EXPECT_EQ(format_calls_, calls);
    format_hook_ = nullptr;
}

TEST(WebLiveView, EachFrameCarriesTheIntrinsicsItWasPosedWithAndTheProjectedAxes) {
    FrameResult r;
    r.frame.gray = cv::Mat(720, 1280, CV_8UC1, cv::Scalar(60));
    fima::pose::CameraIntrinsics camera;
    camera.matrix = cv::Matx33d(900, 0, 640, 0, 905, 360, 0, 0, 1);
    camera.distortion = {-0.2, 0.05, 0.001, -0.002, 0.01};
    r.camera = camera;
    r.pattern_size_mm = 50;
    fima::server::PatternPose pp;
    pp.payload = "P";
    pp.pose.status = fima::pose::PoseStatus::Valid;
    cv::Vec3d rvec(0.2, -0.3, 0.1);
    cv::Matx33d rot;
    cv::Rodrigues(rvec, rot);
    pp.pose.camera_from_target.rotation = rot;
    pp.pose.camera_from_target.translation = {40, -20, 250};
    r.poses.push_back(pp);
    fima::server::PatternPose invalid;
    invalid.payload = "Q";
    r.poses.push_back(invalid);
    const json meta = liveMeta(web::LiveView::encode(r, web::LiveViewOptions{}));
    ASSERT_TRUE(meta["camera"].is_object()) << meta["camera"].dump();
    EXPECT_EQ(meta["camera"]["camera_matrix"][1][1], 905.0);
    EXPECT_EQ(meta["camera"]["distortion"].size(), 5U);
    EXPECT_EQ(meta["camera"]["pattern_size_mm"], 50.0);
    // The axes as OpenCV projects them: the pattern frame's origin and 25 mm along x, y, z,
    // through the distortion.
    std::vector<cv::Point3d> object{{0, 0, 0}, {25, 0, 0}, {0, 25, 0}, {0, 0, 25}};
    std::vector<cv::Point2d> expected;
    cv::projectPoints(object, rvec, cv::Vec3d(40, -20, 250), cv::Mat(camera.matrix), camera.distortion, expected);
    const json& axes = meta["poses"][0]["axes_px"];
    const char* names[] = {"origin", "x", "y", "z"};
    for (std::size_t i = 0; i < 4; ++i) {
        EXPECT_NEAR(axes[names[i]][0].get<double>(), expected[i].x, 1e-6) << names[i];
        EXPECT_NEAR(axes[names[i]][1].get<double>(), expected[i].y, 1e-6) << names[i];
    }
    EXPECT_FALSE(meta["poses"][1].contains("axes_px")); // no valid pose, no axes

    // A frame posed without intrinsics says so.
    r.camera.reset();
    const json bare_meta = liveMeta(web::LiveView::encode(r, web::LiveViewOptions{}));
    EXPECT_TRUE(bare_meta["camera"].is_null());
    EXPECT_FALSE(bare_meta["poses"][0].contains("axes_px"));
}

TEST_F(WebApiTest, BodiesOverTheLimitAre413AndTheServerGoesOn) {
    WebClient a = admin();
    const std::string big(std::size_t{70} * 1024, ' ');
    auto r = a.request(boost::beast::http::verb::put, "/api/settings", "{\"camera.fps\": 30" + big + "}");
    EXPECT_EQ(r.status, 413);
    EXPECT_TRUE(contains(r.error(), "larger")) << r.body;
    // Chunked, with no Content-Length: the parser stops at the limit.
    std::string chunked = "PUT /api/settings HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Type: application/json\r\n"
                          "Cookie: fima_session=" +
                          a.cookie("fima_session") + "\r\nX-CSRF-Token: " + a.cookie("fima_csrf") +
                          "\r\nTransfer-Encoding: chunked\r\n\r\n";
    for (int i = 0; i < 20; ++i)
        chunked += "1000\r\n" + std::string(4096, ' ') + "\r\n";
    chunked += "0\r\n\r\n";
    EXPECT_TRUE(contains(a.raw(chunked), "413 Payload Too Large"));
    EXPECT_EQ(a.get("/api/status").status, 200);
    EXPECT_GE(server_->stats().too_large, 2U);
    EXPECT_EQ(*store_->setting(fima::server::setting::kCameraFps), 60);
}

TEST_F(WebApiTest, UnknownPathsAndDotDotAre404StaticPagesAreServed) {
    WebClient c = client();
    auto index = c.get("/");
    ASSERT_EQ(index.status, 200);
    EXPECT_TRUE(contains(std::string(index.message[boost::beast::http::field::content_type]), "text/html"));
    EXPECT_TRUE(contains(std::string(index.message["Content-Security-Policy"]), "default-src 'self'"));
    EXPECT_EQ(c.get("/app.js").status, 200);
    EXPECT_EQ(c.get("/style.css").status, 200);
    EXPECT_EQ(c.get("/nothing.html").status, 404);
    EXPECT_EQ(c.get("/api/nothing").status, 404);
    EXPECT_EQ(c.get("/api").status, 404);
    for (const char* target : {"/../etc/passwd", "/%2e%2e/etc/passwd", "/static/../../etc/passwd", "/a/./b",
                               "/..%2fetc%2fpasswd", "/%00", "/%zz", "/a\\..\\b"}) {
        const std::string reply =
            c.raw(std::string("GET ") + target + " HTTP/1.1\r\nHost: 127.0.0.1\r\nConnection: close\r\n\r\n");
        EXPECT_TRUE(contains(reply, "HTTP/1.1 404") || contains(reply, "HTTP/1.1 400")) << target << "\n" << reply;
        EXPECT_FALSE(contains(reply, "root:")) << target;
    }
    EXPECT_EQ(c.request(boost::beast::http::verb::post, "/api/status", "{}").status, 405);
    // Not HTTP at all: 400 and closed; the server goes on.
    EXPECT_TRUE(contains(c.raw("HELLO\r\n\r\n"), "400 Bad Request"));
    EXPECT_EQ(c.get("/api/auth/state").status, 200);
}

TEST_F(WebApiTest, MalformedRequestsAre400WithAMessageAndHugeHeaders431) {
    WebClient c = client();
    for (const std::string& bytes :
         {std::string("\x16\x03\x01\x02\x00\x01\x00\x01\xfc\x03\x03\r\n\r\n", 15),
          std::string("GET / HTTP/9.9\r\n\r\n"), std::string("GET / HTTP/1.1\r\nHost x\r\n\r\n"),
          std::string("PUT /api/settings HTTP/1.1\r\nContent-Length: 1\r\nContent-Length: 2\r\n\r\n")}) {
        const std::string reply = c.raw(bytes);
        EXPECT_TRUE(contains(reply, "HTTP/1.1 400 Bad Request")) << bytes << "\n" << reply;
        EXPECT_TRUE(contains(reply, "{\"error\":\"malformed HTTP request: ")) << reply;
    }
    const std::string reply = c.raw("GET / HTTP/1.1\r\nX: " + std::string(17000, 'a') + "\r\n\r\n");
    EXPECT_TRUE(contains(reply, "HTTP/1.1 431 Request Header Fields Too Large")) << reply.substr(0, 200);
    EXPECT_TRUE(contains(reply, "malformed HTTP request")) << reply.substr(0, 200);
    EXPECT_EQ(c.get("/api/auth/state").status, 200);
}

// web::answerBytes (the fuzzer's way in) answers as the running server does.
TEST_F(WebApiTest, AnswerBytesAnswersAsTheServerDoes) {
    WebClient c = client();
    const std::vector<std::string> inputs{
        "GET /api/auth/state HTTP/1.1\r\nHost: 127.0.0.1\r\nConnection: close\r\n\r\n",
        "HEAD / HTTP/1.1\r\nHost: 127.0.0.1\r\nConnection: close\r\n\r\n",
        "GET /api/settings HTTP/1.1\r\nHost: 127.0.0.1\r\nConnection: close\r\n\r\n",
        "PUT /api/settings HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Length: 99999999\r\n\r\n",
        "HELLO\r\n\r\n",
        "GET / HTTP/1.1\r\nX: " + std::string(17000, 'a') + "\r\n\r\n",
        // Two pipelined, the second closing (one input over two lines).
        // NOLINTNEXTLINE(bugprone-suspicious-missing-comma)
        "GET /api/auth/state HTTP/1.1\r\nHost: 127.0.0.1\r\n\r\nGET /nothing HTTP/1.1\r\nHost: "
        "127.0.0.1\r\nConnection: close\r\n\r\n",
    };
    for (const auto& bytes : inputs) {
        const auto exchanges = web::answerBytes(*router_, bytes);
        const std::string reply = c.raw(bytes);
        std::string expected;
        for (const auto& x : exchanges)
            expected += "HTTP/1.1 " + std::to_string(x.response.result_int()) + " ";
        std::string got;
        for (std::size_t at = reply.find("HTTP/1.1 "); at != std::string::npos; at = reply.find("HTTP/1.1 ", at + 1))
            got += reply.substr(at, 13);
        EXPECT_EQ(got, expected) << bytes.substr(0, 80);
        ASSERT_FALSE(exchanges.empty());
        EXPECT_EQ(exchanges.back().response.keep_alive(), false) << bytes.substr(0, 80);
    }
    // HEAD: the GET's length, no body.
    const auto head = web::answerBytes(*router_, inputs[1]);
    ASSERT_EQ(head.size(), 1U);
    EXPECT_TRUE(head[0].head);
    EXPECT_TRUE(head[0].response.body().empty());
    EXPECT_NE(head[0].response[boost::beast::http::field::content_length], "0");
    // Cut short: no answer (the client went away).
    EXPECT_TRUE(web::answerBytes(*router_, "GET / HTTP/1.1\r\nHost:").empty());
    EXPECT_TRUE(web::answerBytes(*router_, "").empty());
}

TEST_F(WebApiTest, ASlowSenderIsClosedAtTheReadTimeout) {
    WebClient c = client();
    const auto t0 = std::chrono::steady_clock::now();
    const std::string reply = c.raw("GET /api/auth/state HTTP/1.1\r\nHost: 127.0.0.1\r\n", std::chrono::seconds(5));
    const auto waited = std::chrono::steady_clock::now() - t0;
    EXPECT_TRUE(reply.empty()) << reply;
    EXPECT_GE(waited, std::chrono::milliseconds(400));
    EXPECT_LT(waited, std::chrono::seconds(4));
    // The deadline closes the socket first; the session counts it when its read handler runs.
    const auto until = std::chrono::steady_clock::now() + std::chrono::seconds(2);
    while (server_->stats().timeouts == 0 && std::chrono::steady_clock::now() < until)
        std::this_thread::sleep_for(std::chrono::milliseconds(5));
    EXPECT_GE(server_->stats().timeouts, 1U);
}

TEST_F(WebApiTest, StatusAndLatestResult) {
    WebClient a = admin();
    EXPECT_TRUE(a.get("/api/result/latest").json()["result"].is_null());
    ASSERT_TRUE(store_->addToCounters({{"reads", 7}, {"no_reads", 2}}));
    publish(cv::Mat(120, 160, CV_8UC1, cv::Scalar(90)), 41);
    auto latest = a.get("/api/result/latest").json();
    EXPECT_EQ(latest["result"]["sequence"], 41);
    EXPECT_EQ(latest["result"]["state"], "no_read");
    auto status = a.get("/api/status").json();
    EXPECT_EQ(status["version"], "test");
    EXPECT_EQ(status["service"]["fps"], 60.0);
    EXPECT_EQ(status["counters"]["reads"], 7);
    EXPECT_EQ(status["counters"]["no_reads"], 2);
    EXPECT_EQ(a.get("/api/live").status, 426); // a plain GET of the WebSocket
    // One camera: the list holds it; no other camera's latest result.
    EXPECT_EQ(a.get("/api/cameras").json(), json::parse(R"({"cameras": [{"number": 1, "name": "sim"}]})"));
    EXPECT_EQ(a.get("/api/result/latest?camera=1").json()["result"]["sequence"], 41);
    const Reply second = a.get("/api/result/latest?camera=2");
    EXPECT_EQ(second.status, 400);
    EXPECT_EQ(second.error(), "no camera 2 (this reader runs camera 1 only)");
}

TEST_F(WebApiTest, CalibrationsUploadListDownloadActivateDelete) {
    WebClient a = admin();
    auto up = a.post("/api/calibrations", {{"name", "bench"}, {"calibration", sampleCalibration(950)}});
    ASSERT_EQ(up.status, 201) << up.body;
    const int id = up.json()["id"];
    auto bad = a.post("/api/calibrations", {{"name", "broken"}, {"calibration", {{"format", "other"}}}});
    EXPECT_EQ(bad.status, 400);
    EXPECT_FALSE(bad.error().empty());
    EXPECT_EQ(a.post("/api/calibrations", {{"name", "no file"}}).status, 400);

    auto list = a.get("/api/calibrations").json()["calibrations"];
    ASSERT_EQ(list.size(), 1U);
    EXPECT_EQ(list[0]["fx"], 950);
    EXPECT_EQ(list[0]["summary"], "1280x720 px, fx 950.0, rms 0.210 px"); // fima config calibration list's words
    EXPECT_FALSE(list[0]["active"].get<bool>());
    auto file = a.get("/api/calibrations/" + std::to_string(id));
    ASSERT_EQ(file.status, 200);
    EXPECT_TRUE(contains(std::string(file.message[boost::beast::http::field::content_disposition]), "bench.json"));
    EXPECT_EQ(json::parse(file.body), sampleCalibration(950));
    EXPECT_EQ(a.get("/api/calibrations/999").status, 404);
    EXPECT_EQ(a.get("/api/calibrations/abc").status, 404);

    EXPECT_EQ(calibration_changes_, 0); // stored, not active: the pose has nothing new
    auto activated = a.post("/api/calibrations/" + std::to_string(id) + "/activate", json::object());
    ASSERT_EQ(activated.status, 200);
    EXPECT_EQ(activated.json()["applies"], "live");
    EXPECT_EQ(calibration_changes_, 1); // the service takes the new intrinsics up
    EXPECT_TRUE((*store_->activeCalibration()).has_value());
    EXPECT_EQ(a.del("/api/calibrations/" + std::to_string(id)).status, 400); // active
    auto second =
        a.post("/api/calibrations", {{"name", "second"}, {"calibration", sampleCalibration()}, {"activate", true}});
    ASSERT_EQ(second.status, 201);
    EXPECT_EQ(a.del("/api/calibrations/" + std::to_string(id)).status, 200);
    EXPECT_EQ(store_->calibrations()->size(), 1U);
}

TEST_F(WebApiTest, MarkerRegistryCrudAndCsvImport) {
    WebClient a = admin();
    ASSERT_EQ(a.post("/api/markers", {{"payload", "ST-001"}, {"name", "Press 1"}}).status, 201);
    EXPECT_EQ(a.post("/api/markers", {{"payload", "ST-001"}}).status, 409);
    EXPECT_EQ(a.post("/api/markers", {{"payload", ""}}).status, 400);
    EXPECT_EQ(a.post("/api/markers", {{"payload", "ST-002"}, {"name", 5}}).status, 400);
    auto list = a.get("/api/markers").json();
    ASSERT_EQ(list["markers"].size(), 1U);
    EXPECT_EQ(list["markers"][0]["ids"].size(), 2U);
    EXPECT_EQ(list["id_count"], 2023);

    ASSERT_EQ(a.put("/api/markers/ST-001", {{"note", "left bay"}}).status, 200);
    auto entry = store_->marker("ST-001");
    EXPECT_EQ((*entry)->name, "Press 1"); // kept
    EXPECT_EQ((*entry)->note, "left bay");
    EXPECT_EQ(a.put("/api/markers/NOPE", {{"note", "x"}}).status, 404);

    auto imported = a.request(boost::beast::http::verb::post, "/api/markers/import",
                              "payload,name,note\nST-010,Bay 10,\nST-011,Bay 11,\"two, words\"\n", "text/csv");
    ASSERT_EQ(imported.status, 200) << imported.body;
    EXPECT_EQ(imported.json()["added"], 2);
    auto dup = a.request(boost::beast::http::verb::post, "/api/markers/import", "ST-020\nST-020\n", "text/csv");
    EXPECT_EQ(dup.status, 400);
    EXPECT_TRUE(contains(dup.error(), "line 2")) << dup.body;
    EXPECT_EQ(store_->markers()->size(), 3U); // all or nothing
    auto update =
        a.request(boost::beast::http::verb::post, "/api/markers/import?update=1", "ST-010,Bay ten\n", "text/csv");
    EXPECT_EQ(update.json()["updated"], 1);
    // A payload with a space and a slash, percent-encoded in the path.
    ASSERT_EQ(a.post("/api/markers", {{"payload", "Line 3/Bay 2"}}).status, 201);
    EXPECT_EQ(a.del("/api/markers/Line%203%2FBay%202").status, 200);
    EXPECT_EQ(a.del("/api/markers/ST-001").status, 200);
    EXPECT_EQ(a.del("/api/markers/ST-001").status, 404);
}

TEST_F(WebApiTest, MarkerAndBoardGeneration) {
    WebClient v = viewer();
    auto svg = v.get("/api/generate/marker?payload=ST-042&size_mm=50&format=svg");
    ASSERT_EQ(svg.status, 200) << svg.body;
    EXPECT_TRUE(contains(svg.body, "<svg"));
    EXPECT_TRUE(contains(std::string(svg.message[boost::beast::http::field::content_disposition]), "ST-042.svg"));
    auto pdf = v.get("/api/generate/marker?payload=ST-042&format=pdf");
    ASSERT_EQ(pdf.status, 200);
    EXPECT_EQ(pdf.body.rfind("%PDF", 0), 0U);
    auto png = v.get("/api/generate/marker?payload=ST-042&format=png&dpi=150");
    ASSERT_EQ(png.status, 200);
    EXPECT_EQ(png.body.substr(1, 3), "PNG");
    const cv::Mat decoded = cv::imdecode(std::vector<uchar>(png.body.begin(), png.body.end()), cv::IMREAD_GRAYSCALE);
    EXPECT_GT(decoded.cols, 250); // 50 mm + quiet zone at 150 dpi
    EXPECT_EQ(v.get("/api/generate/marker?format=svg").status, 400);
    EXPECT_EQ(v.get("/api/generate/marker?payload=ST-042&format=gif").status, 400);
    EXPECT_EQ(v.get("/api/generate/marker?payload=ST-042&size_mm=abc").status, 400);
    const std::string too_long(400, 'A');
    EXPECT_EQ(v.get("/api/generate/marker?payload=" + too_long + "&size_mm=10").status, 400);
    // A raster past 8192 px a side is refused before it is drawn (a viewer's request: 700 mm at
    // 300 dpi would be over 8300 px, 70 MB); the same marker as SVG is fine.
    auto huge = v.get("/api/generate/marker?payload=ST-042&size_mm=700&format=png&dpi=300");
    EXPECT_EQ(huge.status, 400);
    EXPECT_TRUE(contains(huge.error(), "px per side is too large (at most 8192)")) << huge.error();
    EXPECT_EQ(v.get("/api/generate/marker?payload=ST-042&size_mm=700&format=svg").status, 200);
    EXPECT_EQ(v.get("/api/generate/marker?payload=ST-042&size_mm=400&format=png&dpi=300").status, 200);
    auto board = v.get("/api/generate/board?format=pdf");
    ASSERT_EQ(board.status, 200);
    EXPECT_EQ(board.body.rfind("%PDF", 0), 0U);
    EXPECT_EQ(v.get("/api/generate/board?spec=chessboard").status, 400);
}

TEST_F(WebApiTest, EventLogFilterSearchAndExport) {
    ASSERT_TRUE(store_->appendEvents({{0, 1000, EventLevel::Info, "camera", "opened /dev/video0", std::nullopt},
                                      {0, 2000, EventLevel::Warning, "camera", "frame timeout", std::nullopt},
                                      {0, 3000, EventLevel::Error, "modbus", "port in use", std::nullopt}}));
    WebClient v = viewer(); // (its logins are in the event log too, with today's times: to_ms leaves them out)
    auto all = v.get("/api/events?to_ms=5000").json()["events"];
    ASSERT_EQ(all.size(), 3U);
    EXPECT_EQ(all[0]["message"], "port in use"); // newest first
    EXPECT_GE(v.get("/api/events?source=web").json()["events"].size(), 2U);
    auto warnings = v.get("/api/events?level=warning&to_ms=5000").json()["events"];
    ASSERT_EQ(warnings.size(), 2U);
    auto search = v.get("/api/events?q=TIMEOUT").json()["events"];
    ASSERT_EQ(search.size(), 1U);
    EXPECT_EQ(search[0]["message"], "frame timeout");
    EXPECT_EQ(v.get("/api/events?source=modbus").json()["events"].size(), 1U);
    EXPECT_EQ(v.get("/api/events?level=loud").status, 400);
    EXPECT_EQ(v.get("/api/events?limit=0").status, 400);
    EXPECT_EQ(v.get("/api/events?from_ms=x").status, 400);
    auto csv = v.get("/api/events/export?format=csv&level=warning");
    ASSERT_EQ(csv.status, 200);
    EXPECT_EQ(csv.body.rfind("id,time_ms,time_utc,level,source,message,data", 0), 0U) << csv.body;
    EXPECT_TRUE(contains(csv.body, "frame timeout"));
    EXPECT_FALSE(contains(csv.body, "opened"));
    auto jsonl = v.get("/api/events/export?format=jsonl");
    EXPECT_TRUE(contains(jsonl.body, "\"port in use\""));
    EXPECT_EQ(v.get("/api/events/export?format=xml").status, 400);
}

TEST_F(WebApiTest, BackupAndRestoreTheWholeConfiguration) {
    WebClient a = admin();
    ASSERT_EQ(a.put("/api/settings", {{"camera.exposure_us", 1234}}).status, 200);
    ASSERT_EQ(a.post("/api/markers", {{"payload", "ST-7"}}).status, 201);
    auto backup = a.get("/api/config/backup");
    ASSERT_EQ(backup.status, 200);
    const json doc = json::parse(backup.body);
    EXPECT_EQ(doc["format"], "fima-config/1");

    ASSERT_EQ(a.put("/api/settings", {{"camera.exposure_us", 999}}).status, 200);
    ASSERT_EQ(a.del("/api/markers/ST-7").status, 200);
    auto malformed = a.request(boost::beast::http::verb::post, "/api/config/restore", "{not json");
    EXPECT_EQ(malformed.status, 400);
    json broken = doc;
    broken["markers"] = json::array({{{"payload", ""}}});
    EXPECT_EQ(a.post("/api/config/restore", broken).status, 400);
    EXPECT_EQ(*store_->setting(fima::server::setting::kCameraExposureUs), 999); // nothing lost by the refusals

    auto restored = a.post("/api/config/restore", doc);
    ASSERT_EQ(restored.status, 200) << restored.body;
    EXPECT_EQ(*store_->setting(fima::server::setting::kCameraExposureUs), 1234);
    EXPECT_EQ(store_->markers()->size(), 1U);
    EXPECT_EQ(appliedSetting("camera.exposure_us"), 1234);
}

TEST_F(WebApiTest, LiveViewSendsJpegFramesWithTheResultToLoggedInViewersOnly) {
    WebClient v = viewer();
    cv::Mat gray(360, 640, CV_8UC1, cv::Scalar(40));
    cv::rectangle(gray, cv::Rect(100, 100, 200, 120), cv::Scalar(220), cv::FILLED);
    startPublishing(gray, std::chrono::milliseconds(20));

    namespace asio = boost::asio;
    asio::io_context io;
    websocket::stream<asio::ip::tcp::socket> ws(io);
    ws.next_layer().connect({asio::ip::make_address("127.0.0.1"), v.port()});
    ws.set_option(websocket::stream_base::decorator([&](websocket::request_type& req) {
        req.set(boost::beast::http::field::cookie, "fima_session=" + v.cookie("fima_session"));
    }));
    ws.handshake("127.0.0.1", "/api/live");
    boost::beast::flat_buffer buffer;
    ws.read(buffer);
    EXPECT_TRUE(ws.got_binary());
    const std::string message = boost::beast::buffers_to_string(buffer.data());
    ASSERT_GT(message.size(), 4U);
    const std::size_t n = liveMetaSize(message);
    ASSERT_LT(4 + n, message.size());
    const json meta = liveMeta(message);
    EXPECT_EQ(meta["stream"], "sim");
    EXPECT_EQ(meta["camera_number"], 1); // which camera: its number and name
    EXPECT_EQ(meta["camera_name"], "sim");
    EXPECT_EQ(meta["image"]["width"], 640);
    EXPECT_EQ(meta["image"]["jpeg_width"], 320); // the stream's width, apart from the camera's
    const std::string jpeg = message.substr(4 + n);
    const cv::Mat decoded = cv::imdecode(std::vector<uchar>(jpeg.begin(), jpeg.end()), cv::IMREAD_GRAYSCALE);
    ASSERT_EQ(decoded.cols, 320);
    EXPECT_GT(decoded.at<uchar>(80, 100), 180); // the bright rectangle, scaled by half
    EXPECT_LT(decoded.at<uchar>(10, 10), 80);
    ws.close(websocket::close_code::normal);

    // Without a session the upgrade is refused.
    websocket::stream<asio::ip::tcp::socket> anonymous(io);
    anonymous.next_layer().connect({asio::ip::make_address("127.0.0.1"), v.port()});
    boost::beast::websocket::response_type refusal;
    boost::beast::error_code ec;
    anonymous.handshake(refusal, "127.0.0.1", "/api/live", ec);
    EXPECT_TRUE(ec);
    EXPECT_EQ(refusal.result_int(), 401U);
}

TEST_F(WebApiTest, ASlowViewerSkipsFramesAndNeverSlowsThePublisherOrOtherViewers) {
    WebClient v = viewer();
    ASSERT_EQ(admin().put("/api/settings", {{"web.stream_width", 1280}, {"web.jpeg_quality", 95}}).status, 200);
    cv::Mat noise(720, 1280, CV_8UC1);
    cv::randu(noise, 0, 255); // hardly compresses: about 1 MB a frame
    namespace asio = boost::asio;
    asio::io_context io;
    auto connect = [&](websocket::stream<asio::ip::tcp::socket>& ws) { connectLive(ws, v); };
    websocket::stream<asio::ip::tcp::socket> slow(io);
    websocket::stream<asio::ip::tcp::socket> fast(io);
    connect(slow);
    connect(fast);
    startPublishing(noise, std::chrono::milliseconds(16));
    // The fast viewer reads 25 frames while the slow one reads none.
    for (int i = 0; i < 25; ++i)
        readLive(fast, true);
    stopPublishing();
    EXPECT_GT(server_->stats().frames_dropped, 0U);
    EXPECT_LT(longest_publish_us_.load(), 50'000); // the bus never waited for a viewer
    EXPECT_EQ(server_->stats().viewers, 2U);
}

// A viewer gets at most two frames it has not acknowledged: past them frames wait in its queue of
// two (the oldest dropping), so after a pause it is sent the newest frames, not a backlog (which a
// browser that draws slowly would otherwise pile up in the sockets' buffers).
TEST_F(WebApiTest, AViewerGetsAtMostTwoUnacknowledgedFramesAndThenTheNewest) {
    WebClient v = viewer();
    namespace asio = boost::asio;
    asio::io_context io;
    websocket::stream<asio::ip::tcp::socket> ws(io);
    connectLive(ws, v);
    startPublishing(cv::Mat(360, 640, CV_8UC1, cv::Scalar(90)), std::chrono::milliseconds(10));
    const std::uint64_t first = readLive(ws, false);
    const std::uint64_t second = readLive(ws, false);
    EXPECT_GT(second, first);
    std::this_thread::sleep_for(std::chrono::milliseconds(200)); // the second write's completion counted
    const auto sent = server_->stats().frames_sent;
    const auto dropped = server_->stats().frames_dropped;
    std::this_thread::sleep_for(std::chrono::milliseconds(600)); // the stream makes frames meanwhile
    EXPECT_EQ(ws.next_layer().available(), 0U);                  // nothing was written past the window
    EXPECT_EQ(server_->stats().frames_sent, sent);
    EXPECT_GT(server_->stats().frames_dropped, dropped); // the queue of two kept the newest
    // One acknowledgement: one frame more, a newer one than the third would have been.
    ws.write(asio::buffer(std::string_view("ack")));
    const std::uint64_t after = readLive(ws, false);
    EXPECT_GT(after, second + (second - first));
    std::this_thread::sleep_for(std::chrono::milliseconds(400));
    EXPECT_EQ(ws.next_layer().available(), 0U);
    // Acknowledging as it reads, the viewer gets a steady stream.
    ws.write(asio::buffer(std::string_view("ack")));
    ws.write(asio::buffer(std::string_view("ack")));
    std::uint64_t last = after;
    for (int i = 0; i < 5; ++i) {
        const std::uint64_t next = readLive(ws, true);
        EXPECT_GT(next, last);
        last = next;
    }
    // Ten acknowledgements at once let at most ten frames more through, one each, and once they
    // are spent the window is shut again.
    std::this_thread::sleep_for(std::chrono::milliseconds(300));
    const auto full = server_->stats().frames_sent;
    for (int i = 0; i < 10; ++i)
        ws.write(asio::buffer(std::string_view("ack")));
    std::this_thread::sleep_for(std::chrono::milliseconds(400));
    const auto spent = server_->stats().frames_sent;
    EXPECT_GT(spent, full);
    EXPECT_LE(spent, full + 10);
    std::this_thread::sleep_for(std::chrono::milliseconds(400));
    EXPECT_EQ(server_->stats().frames_sent, spent);
    stopPublishing();
}

class WebApiShortIdleTest : public WebApiTest {
  protected:
    WebApiShortIdleTest() { websocket_idle_timeout_ = std::chrono::milliseconds(1000); }
};

// A viewer that connects and then never reads (nor answers the server's ping) is closed at the
// WebSocket idle timeout; one that reads stays.
TEST_F(WebApiShortIdleTest, AViewerThatNeverReadsIsClosedAtTheIdleTimeout) {
    WebClient v = viewer();
    namespace asio = boost::asio;
    asio::io_context io;
    auto connect = [&](websocket::stream<asio::ip::tcp::socket>& ws) { connectLive(ws, v); };
    websocket::stream<asio::ip::tcp::socket> silent(io);
    websocket::stream<asio::ip::tcp::socket> reader(io);
    connect(silent);
    connect(reader);
    startPublishing(cv::Mat(360, 640, CV_8UC1, cv::Scalar(90)), std::chrono::milliseconds(50));
    // The reader reads and acknowledges (and so answers pings) until the silent one is gone.
    const auto until = std::chrono::steady_clock::now() + std::chrono::seconds(30);
    while (server_->stats().viewers > 1 && std::chrono::steady_clock::now() < until)
        readLive(reader, true);
    EXPECT_EQ(server_->stats().viewers, 1U);
    EXPECT_GT(readLive(reader, true), 0U); // the reader is still served
    stopPublishing();
}

class WebApiTwoCamerasTest : public WebApiTest {
  protected:
    WebApiTwoCamerasTest() { cameras_ = {"front", "rear"}; }
};

// Issue 24: each live view shows the one camera it asked for (?camera=K); the broadcaster's bus
// subscription takes the cameras watched, and no other.
TEST_F(WebApiTwoCamerasTest, TheLiveViewOfCamera2CarriesOnlyCamera2sResults) {
    WebClient v = viewer();
    EXPECT_EQ(v.get("/api/cameras").json(),
              json::parse(R"({"cameras": [{"number": 1, "name": "front"}, {"number": 2, "name": "rear"}]})"));
    namespace asio = boost::asio;
    asio::io_context io;
    websocket::stream<asio::ip::tcp::socket> rear(io);
    websocket::stream<asio::ip::tcp::socket> front(io);
    connectLive(rear, v, "/api/live?camera=2");
    connectLive(front, v); // no parameter: camera 1
    // Camera 1 dark, camera 2 bright, published one after the other.
    startPublishing(
        std::vector<cv::Mat>{cv::Mat(360, 640, CV_8UC1, cv::Scalar(30)), cv::Mat(360, 640, CV_8UC1, cv::Scalar(220))},
        std::chrono::milliseconds(5));
    const auto brightness = [](const std::string& message) {
        const std::size_t n = liveMetaSize(message);
        const std::string jpeg = message.substr(4 + n);
        const cv::Mat decoded = cv::imdecode(std::vector<uchar>(jpeg.begin(), jpeg.end()), cv::IMREAD_GRAYSCALE);
        return decoded.empty() ? -1 : static_cast<int>(decoded.at<uchar>(decoded.rows / 2, decoded.cols / 2));
    };
    for (int i = 0; i < 8; ++i) {
        const std::string message = readLiveMessage(rear, true);
        const json meta = liveMeta(message);
        EXPECT_EQ(meta["camera_number"], 2) << meta.dump().substr(0, 200);
        EXPECT_EQ(meta["camera_name"], "rear");
        EXPECT_EQ(meta["stream"], "rear");
        EXPECT_GT(brightness(message), 180);
        const std::string other = readLiveMessage(front, true);
        EXPECT_EQ(liveMeta(other)["camera_number"], 1);
        EXPECT_EQ(liveMeta(other)["camera_name"], "front");
        EXPECT_LT(brightness(other), 80);
    }
    EXPECT_EQ(live_->stats().watched, fima::server::CameraSet::fromBits(3));
    // Camera 1's viewer gone, the subscription takes camera 2's results only.
    front.close(websocket::close_code::normal);
    const auto until = std::chrono::steady_clock::now() + std::chrono::seconds(5);
    while (live_->stats().watched != fima::server::CameraSet::only(2) && std::chrono::steady_clock::now() < until)
        readLive(rear, true);
    EXPECT_EQ(live_->stats().watched, fima::server::CameraSet::only(2));
    EXPECT_EQ(live_->stats().viewers, 1U);
    for (int i = 0; i < 3; ++i)
        EXPECT_EQ(liveMeta(readLiveMessage(rear, true))["camera_number"], 2);
    // Nobody watching: nothing is taken.
    rear.close(websocket::close_code::normal);
    stopPublishing();
    publish(cv::Mat(360, 640, CV_8UC1, cv::Scalar(30)), 1000, 2); // the result that finds no viewer
    const auto gone = std::chrono::steady_clock::now() + std::chrono::seconds(5);
    while (!live_->stats().watched.empty() && std::chrono::steady_clock::now() < gone) {
        std::this_thread::sleep_for(std::chrono::milliseconds(20));
        publish(cv::Mat(360, 640, CV_8UC1, cv::Scalar(30)), 1001, 2);
    }
    EXPECT_TRUE(live_->stats().watched.empty());
    // Each camera's latest result.
    EXPECT_EQ(v.get("/api/result/latest?camera=2").json()["result"]["stream"], "rear");
    EXPECT_EQ(v.get("/api/result/latest").json()["result"]["stream"], "front");
}

// A camera the reader does not run, or anything but a camera number, is refused with 400 before
// the upgrade (after the session's check: no session is 401 whatever it asks); the server goes on.
TEST_F(WebApiTwoCamerasTest, ABadCameraParameterIsRefusedBeforeTheUpgrade) {
    WebClient v = viewer();
    const std::map<std::string, std::string> upgrade{{"Connection", "Upgrade"},
                                                     {"Upgrade", "websocket"},
                                                     {"Sec-WebSocket-Version", "13"},
                                                     {"Sec-WebSocket-Key", "dGhlIHNhbXBsZSBub25jZQ=="}};
    const std::vector<std::pair<std::string, std::string>> refused{
        {"3", "no camera 3 (1 to 2)"},
        {"0", "no camera 0 (1 to 2)"},
        {"99", "no camera 99 (1 to 2)"},
        {"-1", "camera must be a camera number (1 to 2)"},
        {"%2B1", "camera must be a camera number (1 to 2)"}, // +1
        {"1.5", "camera must be a camera number (1 to 2)"},
        {"1e0", "camera must be a camera number (1 to 2)"},
        {"%201", "camera must be a camera number (1 to 2)"}, // " 1"
        {"", "camera must be a camera number (1 to 2)"},
        {"rear", "camera must be a camera number (1 to 2)"},
        {"99999999999999999999999", "camera must be a camera number (1 to 2)"},
        {std::string(3000, '1'), "camera must be a camera number (1 to 2)"},
        {"2&camera=x", "camera must be a camera number (1 to 2)"}, // the last one counts
    };
    for (const auto& [value, error] : refused) {
        const Reply r = v.request(boost::beast::http::verb::get, "/api/live?camera=" + value, "", "", upgrade);
        EXPECT_EQ(r.status, 400) << value.substr(0, 40);
        EXPECT_EQ(r.error(), error) << value.substr(0, 40);
    }
    // The same through a WebSocket client.
    namespace asio = boost::asio;
    asio::io_context io;
    websocket::stream<asio::ip::tcp::socket> bad(io);
    bad.next_layer().connect({asio::ip::make_address("127.0.0.1"), v.port()});
    bad.set_option(websocket::stream_base::decorator([&](websocket::request_type& req) {
        req.set(boost::beast::http::field::cookie, "fima_session=" + v.cookie("fima_session"));
    }));
    websocket::response_type refusal;
    boost::beast::error_code ec;
    bad.handshake(refusal, "127.0.0.1", "/api/live?camera=5", ec);
    EXPECT_TRUE(ec);
    EXPECT_EQ(refusal.result_int(), 400U);
    // Without a session: 401, whatever the camera.
    WebClient nobody = client();
    EXPECT_EQ(nobody.request(boost::beast::http::verb::get, "/api/live?camera=9", "", "", upgrade).status, 401);
    // Not one of them became a viewer, and a good one is served.
    EXPECT_EQ(server_->stats().viewers, 0U);
    EXPECT_EQ(live_->stats().viewers, 0U);
    websocket::stream<asio::ip::tcp::socket> good(io);
    connectLive(good, v, "/api/live?camera=02");
    startPublishing(
        std::vector<cv::Mat>{cv::Mat(120, 160, CV_8UC1, cv::Scalar(30)), cv::Mat(120, 160, CV_8UC1, cv::Scalar(220))},
        std::chrono::milliseconds(10));
    EXPECT_EQ(liveMeta(readLiveMessage(good, true))["camera_number"], 2);
    stopPublishing();
    // The latest result's camera is checked alike.
    EXPECT_EQ(v.get("/api/result/latest?camera=3").status, 400);
    EXPECT_EQ(v.get("/api/result/latest?camera=x").error(), "camera must be a camera number (1 to 2)");
    // answerBytes (the fuzzer's view of a session) refuses it alike, and upgrades a good one.
    const std::string head = "GET /api/live?camera=";
    const std::string rest = " HTTP/1.1\r\nHost: 127.0.0.1\r\nCookie: fima_session=" + v.cookie("fima_session") +
                             "\r\nConnection: Upgrade\r\nUpgrade: websocket\r\nSec-WebSocket-Version: "
                             "13\r\nSec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\n\r\n";
    const auto refused_bytes = web::answerBytes(*router_, head + "3" + rest, {}, true, {}, 2);
    ASSERT_EQ(refused_bytes.size(), 1U);
    EXPECT_EQ(refused_bytes[0].response.result_int(), 400U);
    EXPECT_TRUE(web::answerBytes(*router_, head + "2" + rest, {}, true, {}, 2).empty()); // a viewer from here on
    EXPECT_EQ(web::answerBytes(*router_, head + "2" + rest).size(), 1U);                 // one camera: 400
}

// ---- the settings, the camera format and the calibrations by camera (issue 24) ----

namespace {

// The value of `key` in a GET /api/settings answer, or null when it lists no such key.
json listedValue(const json& list, const std::string& key) {
    for (const auto& s : list["settings"])
        if (s["key"] == key) return s["value"];
    return json();
}

// The events of source "web", one message a line.
std::string webEvents(WebClient& c) {
    const json events = c.get("/api/events?source=web&limit=200").json()["events"];
    std::string all;
    for (const auto& e : events)
        all += e["message"].get<std::string>() + "\n";
    return all;
}

} // namespace

// ?camera=K on the settings: camera K's own values listed, stored and applied live to camera K;
// the reader's keys are camera 1's (refused for camera 2, nothing stored); a camera the reader
// does not run is 400 on every settings route.
TEST_F(WebApiTwoCamerasTest, SettingsAreListedStoredAndAppliedForTheCameraAsked) {
    using namespace fima::server;
    WebClient a = admin();
    const json rear = a.get("/api/settings?camera=2").json();
    EXPECT_EQ(rear["camera"], 2);
    ASSERT_FALSE(rear["settings"].empty());
    for (const auto& s : rear["settings"]) {
        EXPECT_TRUE(s["per_camera"].get<bool>()) << s["key"];
    }
    EXPECT_EQ(listedValue(rear, "camera.exposure_us"), 2000);
    EXPECT_FALSE(listedValue(rear, "docking.geometry").is_null());
    EXPECT_FALSE(listedValue(rear, "light.mode").is_null());
    EXPECT_TRUE(listedValue(rear, "log.level").is_null()); // the reader's
    EXPECT_TRUE(listedValue(rear, "camera.device").is_null());
    const json front = a.get("/api/settings").json();
    EXPECT_EQ(front["camera"], 1);
    EXPECT_FALSE(listedValue(front, "log.level").is_null());
    EXPECT_EQ(a.get("/api/settings?camera=1").json(), front);

    // Camera 2's exposure: stored as its own, applied to it, camera 1's unchanged.
    auto set = a.put("/api/settings?camera=2", {{"camera.exposure_mode", "manual"}, {"camera.exposure_us", 3100}});
    ASSERT_EQ(set.status, 200) << set.body;
    EXPECT_EQ(set.json()["camera"], 2);
    EXPECT_EQ(set.json()["applies"]["camera.exposure_us"], "live");
    EXPECT_EQ(*store_->setting(setting::kCameraExposureUs, 2), 3100);
    EXPECT_EQ(*store_->setting(setting::kCameraExposureUs, 1), 2000);
    EXPECT_EQ(appliedSetting("camera.exposure_us", 2), 3100);
    EXPECT_TRUE(appliedSetting("camera.exposure_us", 1).is_null());
    EXPECT_EQ(listedValue(a.get("/api/settings?camera=2").json(), "camera.exposure_us"), 3100);
    EXPECT_EQ(listedValue(a.get("/api/settings").json(), "camera.exposure_us"), 2000);
    // Camera 2's docking geometry (where it sits on the robot) is its own too.
    json geometry = listedValue(rear, "docking.geometry");
    geometry["camera"]["position_mm"] = {-300, 0, 150};
    ASSERT_EQ(a.put("/api/settings?camera=2", {{"docking.geometry", geometry}}).status, 200);
    EXPECT_EQ((*store_->setting(setting::kDockingGeometry, 2))["camera"]["position_mm"][0], -300.0);
    EXPECT_EQ((*store_->setting(setting::kDockingGeometry, 1))["camera"]["position_mm"][0], 0.0);

    // A reader's key for camera 2: 400 saying so, nothing of the request stored or applied.
    auto reader = a.put("/api/settings?camera=2", {{"camera.gain_db", 3}, {"log.level", "warning"}});
    EXPECT_EQ(reader.status, 400);
    EXPECT_TRUE(contains(reader.error(), "log.level is the reader's")) << reader.body;
    EXPECT_DOUBLE_EQ(*store_->setting(setting::kCameraGainDb, 2), 0.0);
    EXPECT_EQ(*store_->setting(setting::kLogLevel), "info");
    EXPECT_TRUE(appliedSetting("camera.gain_db", 2).is_null());
    EXPECT_EQ(a.del("/api/settings/log.level?camera=2").status, 400);
    // Camera 1's: the reader's keys with it, as before.
    ASSERT_EQ(a.put("/api/settings", {{"log.level", "warning"}}).status, 200);
    EXPECT_EQ(appliedSetting("log.level", 1), "warning");

    // Back to the default, camera 2's alone.
    ASSERT_EQ(a.put("/api/settings", {{"camera.exposure_us", 2500}}).status, 200);
    ASSERT_EQ(a.del("/api/settings/camera.exposure_us?camera=2").status, 200);
    EXPECT_EQ(*store_->setting(setting::kCameraExposureUs, 2), 2000);
    EXPECT_EQ(*store_->setting(setting::kCameraExposureUs, 1), 2500);
    EXPECT_EQ(appliedSetting("camera.exposure_us", 2), 2000);

    // A camera the reader does not run, on every settings route: 400 naming the range.
    for (const auto& [method, target] : std::vector<std::pair<boost::beast::http::verb, std::string>>{
             {boost::beast::http::verb::get, "/api/settings?camera=3"},
             {boost::beast::http::verb::put, "/api/settings?camera=3"},
             {boost::beast::http::verb::delete_, "/api/settings/camera.exposure_us?camera=3"}}) {
        const Reply r = a.request(method, target, R"({"camera.exposure_us": 999})");
        EXPECT_EQ(r.status, 400) << target;
        EXPECT_EQ(r.error(), "no camera 3 (1 to 2)") << target;
    }
    EXPECT_EQ(a.put("/api/settings?camera=x", {{"camera.exposure_us", 999}}).error(),
              "camera must be a camera number (1 to 2)");
    EXPECT_EQ(a.put("/api/settings?camera=0", {{"camera.exposure_us", 999}}).status, 400);
    EXPECT_EQ(*store_->setting(setting::kCameraExposureUs, 1), 2500);
    EXPECT_EQ(*store_->setting(setting::kCameraExposureUs, 2), 2000);
    // A viewer reads camera 2's, and may not change them.
    WebClient v = viewer();
    EXPECT_EQ(v.get("/api/settings?camera=2").status, 200);
    EXPECT_EQ(v.put("/api/settings?camera=2", {{"camera.exposure_us", 999}}).status, 403);

    const std::string all = webEvents(a);
    for (const char* line : {"'admin' changed settings of camera 2 (rear): camera.exposure_mode, camera.exposure_us",
                             "'admin' reset setting camera.exposure_us of camera 2 (rear) to its default",
                             "'admin' changed settings: log.level"})
        EXPECT_TRUE(contains(all, line)) << line << "\n" << all;
    EXPECT_FALSE(contains(all, "camera 3")) << all;
}

// A new resolution or rate for camera K goes to camera K's capture (the service's hook is told
// which camera), worked out over camera K's stored format; refused, nothing of it is stored.
TEST_F(WebApiTwoCamerasTest, ACameraFormatGoesToTheCameraAsked) {
    using namespace fima::server;
    WebClient a = admin();
    ASSERT_EQ(a.put("/api/settings?camera=2", {{"camera.width", 640}, {"camera.height", 360}}).status, 200);
    EXPECT_EQ(formatCameras(), std::vector<int>{2});
    EXPECT_EQ(*store_->setting(setting::kCameraWidth, 2), 640);
    EXPECT_EQ(*store_->setting(setting::kCameraWidth, 1), 1280);
    ASSERT_EQ(a.put("/api/settings", {{"camera.fps", 30}}).status, 200);
    EXPECT_EQ(formatCameras(), (std::vector<int>{2, 1}));
    // Camera 2's own format again: not a change, the camera is not asked.
    ASSERT_EQ(a.put("/api/settings?camera=2", {{"camera.width", 640}}).status, 200);
    EXPECT_EQ(formatCameras().size(), 2U);

    {
        const std::lock_guard lock(applied_mutex_);
        format_hook_ = [](int w, int h, double) -> fima::Expected<std::string> {
            return fima::invalidArgument("the rear camera cannot capture " + std::to_string(w) + "x" +
                                         std::to_string(h));
        };
    }
    auto refused = a.put("/api/settings?camera=2", {{"camera.width", 1920}, {"camera.height", 1080}});
    EXPECT_EQ(refused.status, 422) << refused.body;
    EXPECT_EQ(formatCameras(), (std::vector<int>{2, 1, 2}));
    EXPECT_EQ(*store_->setting(setting::kCameraWidth, 2), 640);
    // A reader's key beside a format for camera 2: 400 before the camera is asked.
    EXPECT_EQ(a.put("/api/settings?camera=2", {{"camera.width", 800}, {"web.port", 9000}}).status, 400);
    EXPECT_EQ(formatCameras().size(), 3U);
    {
        const std::lock_guard lock(applied_mutex_);
        format_hook_ = nullptr;
    }
    // Camera 2's width back to its default: through camera 2.
    ASSERT_EQ(a.del("/api/settings/camera.width?camera=2").status, 200);
    EXPECT_EQ(formatCameras().back(), 2);
    EXPECT_EQ(*store_->setting(setting::kCameraWidth, 2), 1280);
    EXPECT_TRUE(contains(webEvents(a), "for camera 2 (rear), refused: the rear camera cannot capture 1920x1080"));
}

// Calibrations by camera: uploaded for camera 2 (?camera=2), listed with their camera (all, or
// one camera's), activated within their camera; the service told which camera's pose to update.
TEST_F(WebApiTwoCamerasTest, CalibrationsAreEachOfOneCamera) {
    WebClient a = admin();
    auto rear = a.post("/api/calibrations?camera=2", {{"name", "rear-bench"}, {"calibration", sampleCalibration(960)}});
    ASSERT_EQ(rear.status, 201) << rear.body;
    EXPECT_EQ(rear.json()["camera"], 2);
    const std::string rear_id = std::to_string(rear.json()["id"].get<int>());
    auto front = a.post("/api/calibrations",
                        {{"name", "front-bench"}, {"calibration", sampleCalibration(940)}, {"activate", true}});
    ASSERT_EQ(front.status, 201) << front.body;
    EXPECT_EQ(front.json()["camera"], 1);
    EXPECT_EQ(calibrationCameras(), std::vector<int>{1});

    const json all = a.get("/api/calibrations").json()["calibrations"];
    ASSERT_EQ(all.size(), 2U);
    for (const auto& c : all) {
        EXPECT_EQ(c["camera"], c["name"] == "rear-bench" ? 2 : 1) << c.dump();
    }
    const json only_rear = a.get("/api/calibrations?camera=2").json()["calibrations"];
    ASSERT_EQ(only_rear.size(), 1U);
    EXPECT_EQ(only_rear[0]["name"], "rear-bench");
    EXPECT_EQ(a.get("/api/calibrations?camera=1").json()["calibrations"].size(), 1U);
    EXPECT_EQ(a.get("/api/calibrations?camera=5").status, 400);

    // Activated: camera 2's active one, camera 1's stays.
    auto activated = a.post("/api/calibrations/" + rear_id + "/activate", json::object());
    ASSERT_EQ(activated.status, 200) << activated.body;
    EXPECT_EQ(activated.json()["camera"], 2);
    EXPECT_EQ(calibrationCameras(), (std::vector<int>{1, 2}));
    auto active2 = store_->activeCalibration(2);
    ASSERT_TRUE(active2 && active2->has_value());
    EXPECT_EQ((*active2)->name, "rear-bench");
    auto active1 = store_->activeCalibration(1);
    ASSERT_TRUE(active1 && active1->has_value());
    EXPECT_EQ((*active1)->name, "front-bench");

    // A camera the reader does not run: 400, nothing stored.
    EXPECT_EQ(a.post("/api/calibrations?camera=3", {{"name", "third"}, {"calibration", sampleCalibration()}}).error(),
              "no camera 3 (1 to 2)");
    EXPECT_EQ(store_->calibrations()->size(), 2U);
    // Camera 2's uploaded active, then the first deleted: camera 2's pose told each time.
    ASSERT_EQ(a.post("/api/calibrations?camera=2",
                     {{"name", "rear-new"}, {"calibration", sampleCalibration(970)}, {"activate", true}})
                  .status,
              201);
    EXPECT_EQ(calibrationCameras().back(), 2);
    ASSERT_EQ(a.del("/api/calibrations/" + rear_id).status, 200);
    EXPECT_EQ(calibrationCameras(), (std::vector<int>{1, 2, 2, 2}));
    EXPECT_EQ((*store_->activeCalibration(1))->name, "front-bench");

    const std::string events = webEvents(a);
    for (const std::string& line : {"'admin' added calibration " + rear_id + " 'rear-bench' for camera 2 (rear)",
                                    "'admin' activated calibration " + rear_id + " 'rear-bench' of camera 2 (rear)",
                                    "'admin' deleted calibration " + rear_id + " 'rear-bench' of camera 2 (rear)",
                                    std::string("'admin' added calibration 2 'front-bench' as the active one")})
        EXPECT_TRUE(contains(events, line)) << line << "\n" << events;
}

// Each camera has its own wizard: camera 2's captures camera 2's latest frame and its result is
// stored as camera 2's calibration; camera 1's wizard sees none of it.
TEST_F(WebApiTwoCamerasTest, TheWizardOfCamera2CapturesCamera2sFramesAndCalibratesCamera2) {
    WebClient a = admin();
    const auto spec = fima::calib::BoardSpec{};
    auto views = fima::testing::syntheticViews(spec, fima::testing::trueCamera(), 6, 5);
    ASSERT_EQ(views.views.size(), 6U);
    auto started = a.post("/api/calibration/wizard/start?camera=2", {{"board", fima::calib::formatBoardSpec(spec)}});
    ASSERT_EQ(started.status, 200);
    EXPECT_EQ(started.json()["camera"], 2);
    // Camera 1 sees a blank wall, camera 2 the board.
    publish(cv::Mat(views.views[0].image.size(), CV_8UC1, cv::Scalar(128)), 1, 1);
    publish(views.views[0].image, 1, 2);
    auto captured = a.post("/api/calibration/wizard/capture?camera=2", json::object());
    ASSERT_EQ(captured.status, 201) << captured.body;
    EXPECT_EQ(captured.json()["camera"], 2);
    EXPECT_EQ(captured.json()["views"].size(), 1U);
    auto blank = a.post("/api/calibration/wizard/capture", json::object()); // camera 1's frame: no board
    EXPECT_EQ(blank.status, 400);
    EXPECT_TRUE(contains(blank.error(), "not in view")) << blank.body;
    EXPECT_TRUE(a.get("/api/calibration/wizard").json()["views"].empty());
    for (std::size_t i = 1; i < views.views.size(); ++i) {
        std::vector<uchar> png;
        ASSERT_TRUE(cv::imencode(".png", views.views[i].image, png));
        auto up = a.request(boost::beast::http::verb::post,
                            "/api/calibration/wizard/upload?name=" + views.views[i].name + "&camera=2",
                            std::string(png.begin(), png.end()), "image/png");
        ASSERT_EQ(up.status, 201) << up.body;
    }
    EXPECT_EQ(a.get("/api/calibration/wizard?camera=2").json()["views"].size(), 6U);
    EXPECT_EQ(a.post("/api/calibration/wizard/compute", json::object()).status, 400); // camera 1's: no views
    auto computed = a.post("/api/calibration/wizard/compute?camera=2", json::object());
    ASSERT_EQ(computed.status, 200) << computed.body;
    EXPECT_EQ(a.get("/api/calibration/wizard/result").status, 404);
    auto file = a.get("/api/calibration/wizard/result?camera=2");
    ASSERT_EQ(file.status, 200);
    EXPECT_TRUE(
        contains(std::string(file.message[boost::beast::http::field::content_disposition]), "calibration-rear.json"));
    EXPECT_EQ(a.post("/api/calibration/wizard/accept", {{"name", "wizard-front"}}).status, 409);
    auto accepted = a.post("/api/calibration/wizard/accept?camera=2", {{"name", "wizard-rear"}});
    ASSERT_EQ(accepted.status, 201) << accepted.body;
    EXPECT_EQ(accepted.json()["camera"], 2);
    auto active2 = store_->activeCalibration(2);
    ASSERT_TRUE(active2 && active2->has_value());
    EXPECT_EQ((*active2)->name, "wizard-rear");
    EXPECT_FALSE(store_->activeCalibration(1)->has_value());
    EXPECT_EQ(calibrationCameras(), std::vector<int>{2});
    EXPECT_TRUE(contains(webEvents(a), "as " + std::to_string(accepted.json()["id"].get<int>()) +
                                           " 'wizard-rear' for camera 2 (rear), the active one"));
    // A camera the reader does not run, on the wizard's routes.
    EXPECT_EQ(a.get("/api/calibration/wizard?camera=3").status, 400);
    EXPECT_EQ(a.post("/api/calibration/wizard/capture?camera=3", json::object()).status, 400);
    EXPECT_EQ(a.del("/api/calibration/wizard/views/1?camera=3").status, 400);
}

TEST_F(WebApiTest, CalibrationWizardOnSyntheticBoardViews) {
    WebClient a = admin();
    const auto spec = fima::calib::BoardSpec{};
    const auto cam = fima::testing::trueCamera();
    auto views = fima::testing::syntheticViews(spec, cam, 8, 3);
    ASSERT_EQ(views.views.size(), 8U);
    ASSERT_EQ(a.post("/api/calibration/wizard/start", {{"board", fima::calib::formatBoardSpec(spec)}}).status, 200);
    EXPECT_EQ(a.post("/api/calibration/wizard/compute", json::object()).status, 400); // no views
    EXPECT_EQ(a.post("/api/calibration/wizard/capture", json::object()).status, 409); // no camera frame yet
    for (const auto& view : views.views) {
        std::vector<uchar> png;
        ASSERT_TRUE(cv::imencode(".png", view.image, png));
        auto up = a.request(boost::beast::http::verb::post, "/api/calibration/wizard/upload?name=" + view.name,
                            std::string(png.begin(), png.end()), "image/png");
        ASSERT_EQ(up.status, 201) << up.body;
    }
    EXPECT_EQ(
        a.request(boost::beast::http::verb::post, "/api/calibration/wizard/upload", "not an image", "image/png").status,
        400);
    // A few hundred bytes declaring 32000 x 32000 pixels: refused by the header, before OpenCV
    // would take 1 GB and half a minute for it.
    const auto huge = fima::testing::declaredJpeg(32000, 32000);
    auto refused = a.request(boost::beast::http::verb::post, "/api/calibration/wizard/upload",
                             std::string(huge.begin(), huge.end()), "image/jpeg");
    EXPECT_EQ(refused.status, 400);
    EXPECT_TRUE(contains(refused.error(), "32000 x 32000")) << refused.body;
    auto state = a.get("/api/calibration/wizard").json();
    ASSERT_EQ(state["views"].size(), 8U);
    EXPECT_GT(state["views"][0]["corners"], 8);

    // A camera frame of another size is refused; one of the same size is taken.
    publish(cv::Mat(100, 100, CV_8UC1, cv::Scalar(128)), 1);
    EXPECT_EQ(a.post("/api/calibration/wizard/capture", json::object()).status, 400);
    publish(views.views[0].image, 2);
    auto captured = a.post("/api/calibration/wizard/capture", json::object());
    ASSERT_EQ(captured.status, 201) << captured.body;
    ASSERT_EQ(a.del("/api/calibration/wizard/views/" + std::to_string(captured.json()["added"].get<int>())).status,
              200);
    EXPECT_EQ(a.del("/api/calibration/wizard/views/999").status, 404);

    EXPECT_EQ(a.post("/api/calibration/wizard/accept", {{"name", "early"}}).status, 409);
    auto computed = a.post("/api/calibration/wizard/compute", json::object());
    ASSERT_EQ(computed.status, 200) << computed.body;
    const json result = computed.json()["result"];
    EXPECT_NEAR(result["fx"].get<double>(), cam.fx, cam.fx * 0.01);
    EXPECT_LT(result["rms_px"].get<double>(), 1.0);
    EXPECT_GT(result["coverage"]["fraction"].get<double>(), 0.1);
    EXPECT_TRUE(computed.json()["views"][0].contains("rms_px"));
    auto file = a.get("/api/calibration/wizard/result");
    ASSERT_EQ(file.status, 200);
    EXPECT_EQ(json::parse(file.body)["format"], "fima-calibration/1");
    auto accepted = a.post("/api/calibration/wizard/accept", {{"name", "wizard"}});
    ASSERT_EQ(accepted.status, 201) << accepted.body;
    auto active = store_->activeCalibration();
    ASSERT_TRUE(active && active->has_value());
    EXPECT_EQ((*active)->name, "wizard");
}

// Issue 10's rule for the web UI, over the router's own table rather than chosen endpoints: every
// route that changes state is for admins only (but login, first-run setup and logout), and every
// admin route refuses a request without a session (401) and a viewer's, CSRF token included (403),
// changing nothing.
// ---- JSON limits, failures that leak nothing, the audit trail of writes (issue 19) ----

namespace {

// A valid calibration with a field "extra" of `inner` arrays inside one another; `close`: the
// brackets closed (the text is JSON) or left open (a parser must refuse it before the end).
std::string deepCalibration(std::size_t inner, bool close = true) {
    std::string calibration = sampleCalibration(950).dump();
    calibration.pop_back(); // its '}'
    return calibration + ",\"extra\":" + std::string(inner, '[') + (close ? std::string(inner, ']') + "}" : "");
}

// A calibration upload nested `depth` deep in all (the body and the calibration are two levels).
std::string deepCalibrationBody(const std::string& name, std::size_t depth, bool close = true) {
    return "{\"name\":\"" + name + "\",\"calibration\":" + deepCalibration(depth - 2, close) + (close ? "}" : "");
}

// A configuration backup nested `depth` deep in all: document, calibrations, one, its calibration.
std::string deepRestoreBody(std::size_t depth) {
    return R"({"format": "fima-config/1", "settings": {}, "markers": [], "calibrations": [{"name": "x", )"
           R"("calibration": )" +
           deepCalibration(depth - 4) + "}]}";
}

} // namespace

TEST_F(WebApiTest, JsonNestedDeeperThan64IsRefusedOnEveryBodyAndNothingIsStored) {
    WebClient a = admin();
    using boost::beast::http::verb;
    const json settings_before = *store_->settings();
    // At the limit: 64 levels in all (the calibration's own field 62 deep) is taken.
    auto at_limit = a.request(verb::post, "/api/calibrations", deepCalibrationBody("sixty-four", 64));
    ASSERT_EQ(at_limit.status, 201) << at_limit.body.substr(0, 300);
    EXPECT_EQ(a.get("/api/calibrations/" + std::to_string(at_limit.json()["id"].get<int>())).status, 200);
    ASSERT_EQ(a.del("/api/calibrations/" + std::to_string(at_limit.json()["id"].get<int>())).status, 200);

    struct Case {
        const char* what;
        verb method;
        std::string target;
        std::string body;
    };
    const std::string backup = a.get("/api/config/backup").body;
    const std::vector<Case> cases{
        {"calibration, 65", verb::post, "/api/calibrations", deepCalibrationBody("sixty-five", 65)},
        {"calibration, 1 000", verb::post, "/api/calibrations", deepCalibrationBody("thousand", 1000)},
        {"calibration, 100 000", verb::post, "/api/calibrations", deepCalibrationBody("deep", 100'000)},
        {"calibration, 100 000 unclosed", verb::post, "/api/calibrations", deepCalibrationBody("deep", 100'000, false)},
        {"restore, 65", verb::post, "/api/config/restore", deepRestoreBody(65)},
        {"restore, 100 000", verb::post, "/api/config/restore", deepRestoreBody(100'000)},
        {"settings, 65", verb::put, "/api/settings",
         R"({"docking.geometry": )" + std::string(64, '[') + std::string(64, ']') + "}"},
        // PUT /api/settings takes 64 KiB: 60 000 levels fit (100 000 are 413, below).
        {"settings, 60 000", verb::put, "/api/settings", R"({"docking.geometry": )" + std::string(60'000, '[')},
    };
    for (const auto& c : cases) {
        const auto t0 = std::chrono::steady_clock::now();
        auto r = a.request(c.method, c.target, c.body);
        EXPECT_EQ(r.status, 400) << c.what << ": " << r.body.substr(0, 300);
        EXPECT_EQ(r.error(), "JSON nested deeper than 64 levels") << c.what;
        EXPECT_LT(std::chrono::steady_clock::now() - t0, std::chrono::seconds(5)) << c.what;
        // The appliance lives on, nothing stored changed.
        ASSERT_EQ(a.get("/api/status").status, 200) << c.what;
        EXPECT_TRUE(store_->calibrations()->empty()) << c.what;
        EXPECT_EQ(json(*store_->settings()), settings_before) << c.what;
    }
    // A restore at the limit is taken (and replaced by the backup again below).
    auto restore_at_limit = a.request(verb::post, "/api/config/restore", deepRestoreBody(64));
    EXPECT_EQ(restore_at_limit.status, 200) << restore_at_limit.body.substr(0, 300);
    ASSERT_EQ(a.request(verb::post, "/api/config/restore", backup).status, 200);
    auto too_large = a.request(verb::put, "/api/settings", R"({"docking.geometry": )" + std::string(100'000, '['));
    EXPECT_EQ(too_large.status, 413);
    // The restore's refusal left the configuration as it was.
    auto after = json::parse(a.get("/api/config/backup").body);
    auto before = json::parse(backup);
    after.erase("exported_ms");
    before.erase("exported_ms");
    EXPECT_EQ(after, before);
    // The store refuses such a value whoever built it (the DOM here, as a caller might).
    json deep = 1;
    for (int i = 0; i < 100; ++i)
        deep = json::array({std::move(deep)});
    json calibration = sampleCalibration();
    calibration["extra"] = deep;
    auto stored = store_->addCalibration("built", calibration, false);
    ASSERT_FALSE(stored);
    EXPECT_TRUE(contains(stored.error().message, "JSON nested deeper than 64 levels")) << stored.error().message;
    EXPECT_FALSE(store_->setSetting("docking.geometry", deep));
}

TEST_F(WebApiTest, A500SaysWhatFailedWithoutPathSqlOrLibraryTextAndLogsTheDetail) {
    WebClient a = admin();
    // A WebApi of its own on the same store and accounts, whose service log the test reads, and
    // whose status hook throws with a path and SQL in its message.
    std::mutex logged_mutex;
    std::vector<std::string> logged;
    web::WebBackend b;
    b.store = store_.get();
    b.version = "test";
    b.status = []() -> json { throw std::runtime_error("/var/lib/secret/fima.db: SELECT name FROM users"); };
    b.log_event = [&](EventLevel, const std::string& source, const std::string& message) {
        const std::lock_guard lock(logged_mutex);
        logged.push_back(source + ": " + message);
    };
    web::WebApi api(std::move(b), *auth_);
    web::Router router(*auth_);
    api.addRoutes(router);
    const auto request = [&](boost::beast::http::verb method, const std::string& target, const std::string& body) {
        web::Request req{method, target, 11};
        req.set(boost::beast::http::field::host, "127.0.0.1:" + std::to_string(a.port()));
        req.set(boost::beast::http::field::cookie,
                "fima_session=" + a.cookie("fima_session") + "; fima_csrf=" + a.cookie("fima_csrf"));
        req.set(web::kCsrfHeader, a.cookie("fima_csrf"));
        req.set(boost::beast::http::field::content_type, "application/json");
        req.body() = body;
        req.prepare_payload();
        return router.handle(req, "127.0.0.1");
    };
    const std::string path = dir_.file("fima.db");
    const auto leaks = [&](const std::string& body) {
        for (const std::string& word :
             {path, std::string("fima.db"), std::string("SQLite"), std::string("SELECT"), std::string("BEGIN"),
              std::string("INSERT"), std::string("json.exception"), std::string("/var/lib")}) {
            if (contains(body, word)) return word;
        }
        return std::string();
    };

    // A handler's exception: 500 "internal error", the detail in the log only.
    auto thrown = request(boost::beast::http::verb::get, "/api/status", "");
    EXPECT_EQ(static_cast<int>(thrown.result_int()), 500);
    EXPECT_EQ(leaks(thrown.body()), "") << thrown.body();
    EXPECT_TRUE(contains(thrown.body(), "internal error")) << thrown.body();

    // The store failing: another connection holds its write lock past the 2 s busy timeout.
    {
        auto holder = fima::server::SqliteDatabase::open(path, {});
        ASSERT_TRUE(holder) << holder.error().message;
        ASSERT_TRUE(holder->exec("BEGIN IMMEDIATE"));
        auto failed = request(boost::beast::http::verb::post, "/api/markers", R"({"payload": "ST-500"})");
        EXPECT_EQ(static_cast<int>(failed.result_int()), 500);
        EXPECT_EQ(leaks(failed.body()), "") << failed.body();
        EXPECT_TRUE(contains(failed.body(), "the store failed")) << failed.body();
        EXPECT_TRUE(contains(failed.body(), "another process holds its lock")) << failed.body();
        ASSERT_TRUE(holder->exec("ROLLBACK"));
    }
    EXPECT_FALSE(*store_->marker("ST-500"));
    {
        const std::lock_guard lock(logged_mutex);
        std::string all;
        for (const auto& line : logged)
            all += line + "\n";
        EXPECT_TRUE(contains(all, "web: internal error in GET /api/status: /var/lib/secret/fima.db: SELECT")) << all;
        EXPECT_TRUE(contains(all, "web: a request failed: " + path)) << all;
        EXPECT_TRUE(contains(all, "INSERT INTO markers")) << all; // the SQL, for whoever reads the log
    }

    // A 400 keeps its message, without nlohmann's error id: a field of the wrong type.
    auto mistyped =
        a.post("/api/calibrations", {{"name", "x"}, {"calibration", sampleCalibration()}, {"activate", "yes"}});
    EXPECT_EQ(mistyped.status, 400);
    EXPECT_EQ(mistyped.error(), "bad request: type must be boolean, but is string") << mistyped.body;
    auto malformed = a.request(boost::beast::http::verb::put, "/api/settings", "{\"camera.fps\": tru}");
    EXPECT_EQ(malformed.status, 400);
    EXPECT_EQ(malformed.error().rfind("malformed JSON: parse error at line 1, column 19", 0), 0U) << malformed.body;
    EXPECT_EQ(leaks(malformed.body), "") << malformed.body;
}

// The store's file replaced under the running server (`mv backup.db fima.db`): a change is 500
// with what to do and without the path, nothing of it is stored, the session in use goes on, and
// a new login is let in (kept in memory) so that people can see what is wrong.
TEST_F(WebApiTest, AStoreFileReplacedUnderTheServerRefusesChangesSayingRestartAndLoginsGoOn) {
    WebClient a = admin();
    ASSERT_EQ(a.put("/api/settings", {{"web.jpeg_quality", 40}}).status, 200);
    const std::string path = dir_.file("fima.db");
    ASSERT_TRUE(store_->backupDatabase(dir_.file("backup.db")));
    ASSERT_EQ(std::rename(dir_.file("backup.db").c_str(), path.c_str()), 0);
    auto refused = a.put("/api/settings", {{"web.jpeg_quality", 41}});
    EXPECT_EQ(refused.status, 500);
    EXPECT_EQ(refused.error(), "the store failed: its file was removed or replaced under the running reader (restart "
                               "the reader); nothing of this change was saved; see the event log")
        << refused.body;
    EXPECT_FALSE(contains(refused.body, "fima.db")) << refused.body;
    EXPECT_EQ(a.post("/api/markers", {{"payload", "ST-001"}}).status, 500);
    EXPECT_FALSE(*store_->marker("ST-001"));
    EXPECT_EQ(*store_->setting(fima::server::setting::kWebJpegQuality), 40);
    EXPECT_EQ(a.get("/api/status").status, 200);
    WebClient b = client();
    EXPECT_EQ(b.post("/api/auth/login", {{"user", "admin"}, {"password", kPassword}}).status, 200);
    EXPECT_EQ(b.get("/api/settings").status, 200);
}

TEST_F(WebApiTest, EveryCalibrationMarkerAndSettingWriteLeavesAnEventWithTheUser) {
    WebClient a = admin();
    using boost::beast::http::verb;
    auto up = a.post("/api/calibrations", {{"name", "bench"}, {"calibration", sampleCalibration(950)}});
    ASSERT_EQ(up.status, 201);
    const std::string id = std::to_string(up.json()["id"].get<int>());
    ASSERT_EQ(
        a.post("/api/calibrations", {{"name", "second"}, {"calibration", sampleCalibration()}, {"activate", true}})
            .status,
        201);
    ASSERT_EQ(a.post("/api/calibrations/" + id + "/activate", json::object()).status, 200);
    ASSERT_EQ(a.post("/api/calibrations/" + std::to_string(std::stoi(id) + 1) + "/activate", json::object()).status,
              200);
    ASSERT_EQ(a.del("/api/calibrations/" + id).status, 200);
    ASSERT_EQ(a.post("/api/markers", {{"payload", "ST-001"}, {"name", "Press 1"}}).status, 201);
    ASSERT_EQ(a.put("/api/markers/ST-001", {{"note", "left bay"}}).status, 200);
    ASSERT_EQ(a.del("/api/markers/ST-001").status, 200);
    ASSERT_EQ(a.request(verb::post, "/api/markers/import", "ST-010,Bay 10\nST-011\n", "text/csv").status, 200);
    ASSERT_EQ(a.put("/api/settings", {{"camera.fps", 30}}).status, 200);
    ASSERT_EQ(a.del("/api/settings/camera.fps").status, 200);
    // Refused writes leave none.
    EXPECT_EQ(a.post("/api/markers", {{"payload", ""}}).status, 400);
    EXPECT_EQ(a.del("/api/calibrations/999").status, 400);

    auto events = a.get("/api/events?source=web&limit=100").json()["events"];
    std::string all;
    for (const auto& e : events) {
        EXPECT_GT(e["time_ms"].get<std::int64_t>(), 0);
        all += e["message"].get<std::string>() + "\n";
    }
    for (const std::string& line :
         {"'admin' added calibration " + id + " 'bench'",
          "'admin' added calibration " + std::to_string(std::stoi(id) + 1) + " 'second' as the active one",
          "'admin' activated calibration " + id + " 'bench'", "'admin' deleted calibration " + id + " 'bench'",
          std::string("'admin' registered marker 'ST-001'"), std::string("'admin' changed marker 'ST-001'"),
          std::string("'admin' deleted marker 'ST-001'"), std::string("'admin' imported markers: 2 added, 0 updated"),
          std::string("'admin' changed settings: camera.fps"),
          std::string("'admin' reset setting camera.fps to its default")})
        EXPECT_TRUE(contains(all, line)) << line << "\n" << all;
    EXPECT_FALSE(contains(all, "marker ''")) << all;
    EXPECT_FALSE(contains(all, "calibration 999")) << all;
}

TEST_F(WebApiTest, EveryRouteThatChangesStateIsForAdminsOnly) {
    WebClient v = viewer();
    WebClient a = admin();
    WebClient nobody = client();
    const auto snapshot = [&] {
        return a.get("/api/users").body + a.get("/api/settings").body + a.get("/api/markers").body +
               a.get("/api/calibrations").body;
    };
    const std::string before = snapshot();
    const std::set<std::string> public_writes = {"/api/auth/setup", "/api/auth/login"};
    int admin_writes = 0;
    int admin_reads = 0;
    std::set<std::string> viewer_reads;
    for (const auto& r : router_->routes()) {
        const bool writes = r.method != boost::beast::http::verb::get && r.method != boost::beast::http::verb::head;
        if (writes && public_writes.count(r.pattern) != 0U) {
            EXPECT_EQ(r.access, web::Access::Public) << r.pattern;
            continue;
        }
        // A user's own session and password: theirs to end or change (the password only with the
        // current one: AUserChangesTheirOwnPasswordWithTheCurrentOne); their own sessions ended
        // (another user's only by an admin: test_admin_api.cpp).
        if (writes && (r.pattern == "/api/auth/logout" || r.pattern == "/api/auth/password" ||
                       r.pattern == "/api/sessions/{id}" || r.pattern == "/api/auth/sessions/end-others")) {
            EXPECT_EQ(r.access, web::Access::Viewer) << r.pattern;
            continue;
        }
        if (writes) {
            EXPECT_EQ(r.access, web::Access::Admin) << boost::beast::http::to_string(r.method) << " " << r.pattern;
        }
        std::string target;
        for (std::size_t start = 1; start <= r.pattern.size();) {
            const auto end = std::min(r.pattern.find('/', start), r.pattern.size());
            const std::string segment = r.pattern.substr(start, end - start);
            target += "/" + (segment.front() == '{' ? std::string("x") : segment);
            start = end + 1;
        }
        const std::string what = std::string(boost::beast::http::to_string(r.method)) + " " + target;
        // What a viewer reads needs a session too (the status, the camera list, the live view, ...).
        if (r.access == web::Access::Viewer) {
            viewer_reads.insert(what);
            if (!writes) { EXPECT_EQ(nobody.request(r.method, target).status, 401) << what; }
        }
        if (r.access != web::Access::Admin) continue;
        EXPECT_EQ(nobody.request(r.method, target, "{}").status, 401) << what;
        EXPECT_EQ(v.request(r.method, target, "{}").status, 403) << what;
        (writes ? admin_writes : admin_reads) += 1;
    }
    EXPECT_GE(admin_writes, 15); // the table is the API's, not an empty one
    EXPECT_GE(admin_reads, 2);   // users, backup
    for (const char* read : {"GET /api/status", "GET /api/cameras", "GET /api/result/latest", "GET /api/live"})
        EXPECT_EQ(viewer_reads.count(read), 1U) << read;
    EXPECT_EQ(snapshot(), before);
}

// Issue 10: secrets never logged. The web's audit trail (events of source "web") records the
// security-relevant actions; it, and every log line (spdlog, at trace level), written while
// accounts are set up, logged into, refused, changed and backed up holds none of the passwords,
// session tokens or CSRF tokens used.
TEST_F(WebApiTest, NoPasswordOrTokenReachesTheLogOrTheEventLog) {
    auto sink = std::make_shared<spdlog::sinks::ringbuffer_sink_mt>(100000);
    auto logger = spdlog::default_logger();
    const auto level = logger->level();
    logger->sinks().push_back(sink);
    logger->set_level(spdlog::level::trace);
    const std::string viewer_password = "op-secret-Zq81";
    const std::string new_password = "changed-secret-Hv27";
    const std::string wrong_password = "wrong-secret-Kp44";
    WebClient a = admin();
    EXPECT_EQ(a.post("/api/users", {{"user", "op"}, {"password", viewer_password}, {"role", "viewer"}}).status, 201);
    WebClient v = client();
    EXPECT_EQ(v.post("/api/auth/login", {{"user", "op"}, {"password", wrong_password}}).status, 401);
    EXPECT_EQ(v.post("/api/auth/login", {{"user", "op"}, {"password", viewer_password}}).status, 200);
    EXPECT_EQ(a.put("/api/users/op/password", {{"password", new_password}}).status, 200);
    EXPECT_EQ(a.put("/api/settings", {{"camera.fps", 30}}).status, 200);
    EXPECT_EQ(a.get("/api/config/backup").status, 200);
    const auto secrets = std::vector<std::string>{kPassword,
                                                  viewer_password,
                                                  new_password,
                                                  wrong_password,
                                                  a.cookie("fima_session"),
                                                  a.cookie("fima_csrf"),
                                                  v.cookie("fima_session")};
    logger->flush();
    std::string logged;
    for (const auto& line : sink->last_formatted())
        logged += line;
    logger->sinks().pop_back();
    logger->set_level(level);
    auto events = store_->events({});
    ASSERT_TRUE(events) << events.error().message;
    for (const auto& e : *events)
        logged += e.source + " " + e.message + " " + (e.data ? e.data->dump() : "") + "\n";
    // The audit trail is there (so the search below searched something), in names and keys.
    for (const char* line :
         {"first admin 'admin' set up", "'admin' added viewer 'op'", "login refused for 'op' from",
          "'op' logged in from", "'admin' changed the password of 'op'", "'admin' changed settings: camera.fps"})
        EXPECT_NE(logged.find(line), std::string::npos) << line << "\n" << logged;
    for (const auto& secret : secrets) {
        ASSERT_GE(secret.size(), 8U); // the cookies were set: the check is not against ""
        EXPECT_EQ(logged.find(secret), std::string::npos) << "a secret in the log";
    }
}
