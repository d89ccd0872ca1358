// What the web port admits before any handler runs (issue 19, docs/security.md "The web port"):
// the header's framing and Host (checkRequestHeader), access checked as soon as the header is in
// (a body is never read for a request that will be refused), the route's body limit set at the
// header (not Beast's 1 MiB), connections per client address and the header deadline, the body
// budget, the live view's Origin and viewer caps; and the Authenticator's back-off by address,
// the first start's one-time setup code, and the throttled, escaped audit lines.
#include <gtest/gtest.h>

#include <thread>

#include <boost/asio/executor_work_guard.hpp>
#include <boost/beast/websocket.hpp>

#include "core/common/log_text.hpp"
#include "server/store/store.hpp"
#include "tests/support/store_test_support.hpp"
#include "tests/support/strings.hpp"
#include "tests/web/web_test_client.hpp"
#include "web/authenticator.hpp"
#include "web/event_throttle.hpp"
#include "web/http_server.hpp"
#include "web/live_view.hpp"
#include "web/router.hpp"

namespace {

namespace asio = boost::asio;
namespace beast = boost::beast;
namespace http = beast::http;
namespace websocket = beast::websocket;
using fima::web::testing::readUntilClosed;
namespace web = fima::web;
using asio::ip::tcp;
using fima::server::Store;
using fima::server::testing::TempDir;
using fima::web::testing::WebClient;
using nlohmann::json;

using fima::web::testing::kPassword;
constexpr std::size_t kBigLimit = std::size_t{16} * 1024 * 1024;

using fima::testing::contains;

web::Request header(std::initializer_list<std::pair<std::string, std::string>> fields) {
    web::Request r{http::verb::get, "/", 11};
    for (const auto& [name, value] : fields)
        r.insert(name, value);
    return r;
}

// ---- checkRequestHeader: a pure function of the header and where it came ----

TEST(CheckRequestHeader, TakesOneHostNamingThisReader) {
    const web::ConnectionInfo loopback; // 127.0.0.1
    const std::vector<std::string> names{"reader-07.plant.example"};
    for (const char* host : {"127.0.0.1", "127.0.0.1:8080", "localhost:8080", "LOCALHOST", "reader-07.plant.example",
                             "Reader-07.Plant.Example:443"}) {
        EXPECT_FALSE(web::checkRequestHeader(header({{"Host", host}}), loopback, names)) << host;
    }
    for (const char* host : {"reader.attacker.example", "reader.attacker.example:8080", "127.0.0.2", "", ":8080",
                             "127.0.0.1:", "127.0.0.1:80a", "[::1", "127.0.0.1:123456"}) {
        const auto refusal = web::checkRequestHeader(header({{"Host", host}}), loopback, names);
        ASSERT_TRUE(refusal) << host;
        EXPECT_EQ(refusal->result(), http::status::bad_request) << host;
    }
    // None, or two.
    EXPECT_TRUE(web::checkRequestHeader(header({}), loopback, names));
    EXPECT_TRUE(web::checkRequestHeader(header({{"Host", "127.0.0.1"}, {"Host", "127.0.0.1"}}), loopback, names));
    // "localhost" only where the client connected to a loopback address; IPv6 in brackets.
    web::ConnectionInfo lan{"192.168.10.7", false, "192.168.10.20"};
    EXPECT_FALSE(web::checkRequestHeader(header({{"Host", "192.168.10.7:8080"}}), lan, {}));
    EXPECT_TRUE(web::checkRequestHeader(header({{"Host", "localhost:8080"}}), lan, {}));
    web::ConnectionInfo v6{"::1", true, "::1"};
    EXPECT_FALSE(web::checkRequestHeader(header({{"Host", "[::1]:8080"}}), v6, {}));
    EXPECT_FALSE(web::checkRequestHeader(header({{"Host", "[::1]"}}), v6, {}));
}

TEST(CheckRequestHeader, RefusesAnyTransferEncodingButChunkedAndAmbiguousLengths) {
    const web::ConnectionInfo loopback;
    EXPECT_FALSE(
        web::checkRequestHeader(header({{"Host", "127.0.0.1"}, {"Transfer-Encoding", "chunked"}}), loopback, {}));
    EXPECT_FALSE(
        web::checkRequestHeader(header({{"Host", "127.0.0.1"}, {"Transfer-Encoding", " Chunked "}}), loopback, {}));
    for (const char* te : {"xchunked", "chunked, identity", "identity", "gzip, chunked", ""}) {
        const auto refusal =
            web::checkRequestHeader(header({{"Host", "127.0.0.1"}, {"Transfer-Encoding", te}}), loopback, {});
        ASSERT_TRUE(refusal) << te;
        EXPECT_TRUE(contains(refusal->body(), "Transfer-Encoding")) << refusal->body();
    }
    EXPECT_TRUE(web::checkRequestHeader(
        header({{"Host", "127.0.0.1"}, {"Transfer-Encoding", "chunked"}, {"Transfer-Encoding", "chunked"}}), loopback,
        {}));
    EXPECT_TRUE(web::checkRequestHeader(
        header({{"Host", "127.0.0.1"}, {"Transfer-Encoding", "chunked"}, {"Content-Length", "5"}}), loopback, {}));
}

// ---- the server: a small router over a real store ----

class AdmissionTest : public ::testing::Test {
  protected:
    void SetUp() override {
        auto opened = Store::open(dir_.file("fima.db"));
        ASSERT_TRUE(opened) << opened.error().message;
        store_ = std::move(*opened);
        web::AuthOptions ao;
        ao.pbkdf2_iterations = 1000;
        auth_ = std::make_unique<web::Authenticator>(*store_, ao);
        live_ = std::make_unique<web::LiveView>(bus_, web::LiveViewOptions{});
        router_ = std::make_unique<web::Router>(*auth_);
        // An admin upload route with a large limit that answers with the body's size, and the live view.
        router_->add(
            http::verb::post, "/api/upload", web::Access::Admin,
            [this](web::RequestContext& ctx) {
                handled_ += 1;
                return web::jsonResponse({{"bytes", ctx.request.body().size()}});
            },
            kBigLimit);
        router_->add(http::verb::get, "/api/ping", web::Access::Public, [](web::RequestContext&) {
            return web::jsonResponse({{"ok", true}});
        });
        router_->add(http::verb::get, "/api/live", web::Access::Viewer,
                     [](web::RequestContext&) { return web::errorResponse(http::status::bad_request, "upgrade"); });
        auto grant =
            auth_->setup("admin", kPassword, auth_->setupCode(), "127.0.0.1", web::Authenticator::Clock::now());
        ASSERT_TRUE(std::holds_alternative<web::LoginGrant>(grant));
        admin_ = std::get<web::LoginGrant>(grant);
    }

    void startServer(const web::HttpServerOptions& options) {
        server_ = std::make_unique<web::HttpServer>(io_, *router_, live_.get(),
                                                    tcp::endpoint(asio::ip::make_address("127.0.0.1"), 0), options);
        ASSERT_TRUE(server_->start());
        io_thread_ = std::thread([this] { io_.run(); });
    }

    void TearDown() override {
        if (server_) server_->stop();
        work_.reset();
        io_.stop();
        if (io_thread_.joinable()) io_thread_.join();
    }

    [[nodiscard]] unsigned short port() const { return server_->localEndpoint().port(); }

    // A connection to the server from `from` (any 127/8 address is this machine's loopback).
    tcp::socket connectFrom(const std::string& from) {
        tcp::socket s(client_io_);
        s.open(tcp::v4());
        s.bind(tcp::endpoint(asio::ip::make_address(from), 0));
        s.connect(tcp::endpoint(asio::ip::make_address("127.0.0.1"), port()));
        return s;
    }

    std::string adminHeaders() const {
        return "Cookie: fima_session=" + admin_.session_token + "\r\nX-CSRF-Token: " + admin_.principal.csrf_token +
               "\r\n";
    }

    TempDir dir_;
    std::unique_ptr<Store> store_;
    std::unique_ptr<web::Authenticator> auth_;
    fima::server::ResultBus bus_;
    std::unique_ptr<web::LiveView> live_;
    std::unique_ptr<web::Router> router_;
    web::LoginGrant admin_;
    std::atomic<int> handled_{0};
    asio::io_context io_;
    asio::io_context client_io_;
    asio::executor_work_guard<asio::io_context::executor_type> work_ = asio::make_work_guard(io_);
    std::unique_ptr<web::HttpServer> server_;
    std::thread io_thread_;
};

TEST_F(AdmissionTest, ABodyOverOneMebibyteWithinTheRoutesLimitIsRead) {
    const std::string body(std::size_t{3} * 1024 * 1024, 'x');
    const std::string request =
        "POST /api/upload HTTP/1.1\r\nHost: 127.0.0.1\r\n" + adminHeaders() +
        "Content-Type: application/octet-stream\r\nContent-Length: " + std::to_string(body.size()) +
        "\r\nConnection: close\r\n\r\n";
    const auto exchanges = web::answerBytes(*router_, request + body);
    ASSERT_EQ(exchanges.size(), 1U);
    EXPECT_EQ(exchanges[0].response.result(), http::status::ok) << exchanges[0].response.body();
    EXPECT_EQ(json::parse(exchanges[0].response.body())["bytes"], body.size());
    // Past the route's limit: 413 from the header alone.
    const auto over = web::answerBytes(*router_, "POST /api/upload HTTP/1.1\r\nHost: 127.0.0.1\r\n" + adminHeaders() +
                                                     "Content-Length: " + std::to_string(kBigLimit + 1) + "\r\n\r\n");
    ASSERT_EQ(over.size(), 1U);
    EXPECT_EQ(over[0].response.result(), http::status::payload_too_large);
    // The same through the server's sockets.
    startServer({});
    WebClient c(port());
    c.setCookie("fima_session", admin_.session_token);
    c.setCookie("fima_csrf", admin_.principal.csrf_token);
    const auto reply = c.request(http::verb::post, "/api/upload", body, "application/octet-stream");
    EXPECT_EQ(reply.status, 200) << reply.body;
}

TEST_F(AdmissionTest, ARequestThatWillBeRefusedIsAnsweredFromItsHeaderItsBodyUnread) {
    // Only headers: a refusal comes without a byte of the body (answerBytes answers nothing for a
    // request whose body it waits for).
    const std::string unauthenticated =
        "POST /api/upload HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Length: 16000000\r\n\r\n";
    auto x = web::answerBytes(*router_, unauthenticated);
    ASSERT_EQ(x.size(), 1U);
    EXPECT_EQ(x[0].response.result(), http::status::unauthorized);
    x = web::answerBytes(*router_, "POST /api/upload HTTP/1.1\r\nHost: 127.0.0.1\r\nCookie: fima_session=" +
                                       admin_.session_token + "\r\nTransfer-Encoding: chunked\r\n\r\n");
    ASSERT_EQ(x.size(), 1U);
    EXPECT_EQ(x[0].response.result(), http::status::forbidden) << x[0].response.body(); // no CSRF token
    x = web::answerBytes(*router_, "POST /api/upload HTTP/1.1\r\nHost: 127.0.0.1\r\n" + adminHeaders() +
                                       "Origin: http://127.0.0.1:1\r\nContent-Length: 10\r\n\r\n");
    ASSERT_EQ(x.size(), 1U);
    EXPECT_EQ(x[0].response.result(), http::status::forbidden) << x[0].response.body();
    // The admin's own request waits for its body.
    EXPECT_TRUE(web::answerBytes(*router_, "POST /api/upload HTTP/1.1\r\nHost: 127.0.0.1\r\n" + adminHeaders() +
                                               "Content-Length: 10\r\n\r\n")
                    .empty());
    EXPECT_EQ(handled_, 0);

    // Over a socket: the 401 arrives while the client has sent the header only.
    startServer({});
    auto s = connectFrom("127.0.0.1");
    asio::write(s, asio::buffer(unauthenticated));
    const std::string reply = readUntilClosed(s, std::chrono::seconds(5));
    EXPECT_TRUE(contains(reply, "HTTP/1.1 401")) << reply;
    EXPECT_EQ(handled_, 0);
}

TEST_F(AdmissionTest, SmugglingPrimitivesAre400AndClose) {
    startServer({});
    for (const std::string te : {"xchunked", "chunked, identity"}) {
        auto s = connectFrom("127.0.0.1");
        const std::string inner = "GET /api/ping HTTP/1.1\r\nHost: 127.0.0.1\r\n\r\n";
        asio::write(s, asio::buffer("POST /api/ping HTTP/1.1\r\nHost: 127.0.0.1\r\nTransfer-Encoding: " + te +
                                    "\r\n\r\n" + inner));
        const std::string reply = readUntilClosed(s, std::chrono::seconds(5));
        EXPECT_TRUE(contains(reply, "HTTP/1.1 400")) << te << "\n" << reply;
        EXPECT_EQ(reply.find("HTTP/1.1", 1), std::string::npos) << "a second response: " << reply;
    }
    for (const std::string& head : {std::string("GET /api/ping HTTP/1.1\r\n\r\n"),
                                    std::string("GET /api/ping HTTP/1.1\r\nHost: 127.0.0.1\r\nHost: 127.0.0.1\r\n\r\n"),
                                    std::string("GET /api/ping HTTP/1.1\r\nHost: reader.attacker.example\r\n\r\n")}) {
        auto s = connectFrom("127.0.0.1");
        asio::write(s, asio::buffer(head));
        const std::string reply = readUntilClosed(s, std::chrono::seconds(5));
        EXPECT_TRUE(contains(reply, "HTTP/1.1 400")) << head << "\n" << reply;
    }
    EXPECT_GE(server_->stats().rejected, 5U);
}

TEST_F(AdmissionTest, OneAddressGetsItsShareOfConnectionsAndSilentOnesMeetTheHeaderDeadline) {
    web::HttpServerOptions o;
    o.max_connections = 12;
    o.max_per_address = 4;
    o.header_timeout = std::chrono::milliseconds(600);
    startServer(o);
    std::vector<tcp::socket> silent;
    silent.reserve(4);
    for (int i = 0; i < 4; ++i)
        silent.push_back(connectFrom("127.0.0.2"));
    // The fifth from that address is answered 503 at once.
    auto fifth = connectFrom("127.0.0.2");
    const std::string refused = readUntilClosed(fifth, std::chrono::seconds(3));
    EXPECT_TRUE(contains(refused, "HTTP/1.1 503")) << refused;
    EXPECT_TRUE(contains(refused, "from this address")) << refused;
    // Another address is served meanwhile.
    auto other = connectFrom("127.0.0.1");
    asio::write(other,
                asio::buffer(std::string("GET /api/ping HTTP/1.1\r\nHost: 127.0.0.1\r\nConnection: close\r\n\r\n")));
    EXPECT_TRUE(contains(readUntilClosed(other, std::chrono::seconds(3)), "HTTP/1.1 200"));
    // The silent ones are closed at the header deadline (a read returns end of file).
    const auto t0 = std::chrono::steady_clock::now();
    for (auto& s : silent)
        EXPECT_EQ(readUntilClosed(s, std::chrono::seconds(5)), "");
    EXPECT_LT(std::chrono::steady_clock::now() - t0, std::chrono::seconds(4));
    // Their slots are free again.
    auto again = connectFrom("127.0.0.2");
    asio::write(again,
                asio::buffer(std::string("GET /api/ping HTTP/1.1\r\nHost: 127.0.0.1\r\nConnection: close\r\n\r\n")));
    EXPECT_TRUE(contains(readUntilClosed(again, std::chrono::seconds(3)), "HTTP/1.1 200"));
}

TEST_F(AdmissionTest, BodiesBeyondTheBudgetWaitTheirTurn) {
    web::HttpServerOptions o;
    o.body_budget = 1000;
    startServer(o);
    // One admin upload holds 800 bytes of the budget (its body comes slowly)...
    auto first = connectFrom("127.0.0.1");
    asio::write(first, asio::buffer("POST /api/upload HTTP/1.1\r\nHost: 127.0.0.1\r\n" + adminHeaders() +
                                    "Content-Length: 800\r\n\r\n"));
    std::this_thread::sleep_for(std::chrono::milliseconds(200));
    // ...so a second one of 400 is told to come back, before its body is read.
    auto second = connectFrom("127.0.0.1");
    asio::write(second, asio::buffer("POST /api/upload HTTP/1.1\r\nHost: 127.0.0.1\r\n" + adminHeaders() +
                                     "Content-Length: 400\r\n\r\n"));
    const std::string busy = readUntilClosed(second, std::chrono::seconds(3));
    EXPECT_TRUE(contains(busy, "HTTP/1.1 503")) << busy;
    EXPECT_TRUE(contains(busy, "Retry-After: 1")) << busy;
    // The first completes; then the budget is free again.
    asio::write(first, asio::buffer(std::string(800, 'a')));
    const std::string done = readUntilClosed(first, std::chrono::seconds(1));
    EXPECT_TRUE(contains(done, "\"bytes\":800")) << done;
    first.close();
    WebClient c(port());
    c.setCookie("fima_session", admin_.session_token);
    c.setCookie("fima_csrf", admin_.principal.csrf_token);
    EXPECT_EQ(c.request(http::verb::post, "/api/upload", std::string(900, 'b'), "text/plain").status, 200);
}

TEST_F(AdmissionTest, LiveViewNeedsThisReadersOriginAndHasViewerCaps) {
    web::HttpServerOptions o;
    o.max_viewers = 3;
    o.max_viewers_per_session = 2;
    startServer(o);
    live_->start();
    const auto open = [&](const web::LoginGrant& who, const std::string& origin) {
        auto ws = std::make_unique<websocket::stream<tcp::socket>>(client_io_);
        ws->next_layer().connect({asio::ip::make_address("127.0.0.1"), port()});
        const std::string cookie = "fima_session=" + who.session_token;
        ws->set_option(websocket::stream_base::decorator([cookie, origin](websocket::request_type& req) {
            req.set(http::field::cookie, cookie);
            if (!origin.empty()) req.set(http::field::origin, origin);
        }));
        websocket::response_type res;
        beast::error_code ec;
        ws->handshake(res, "127.0.0.1:" + std::to_string(port()), "/api/live", ec);
        return std::make_pair(std::move(ws), static_cast<int>(res.result_int()));
    };
    const std::string same = "http://127.0.0.1:" + std::to_string(port());
    EXPECT_EQ(open(admin_, "http://127.0.0.1:1").second, 403);
    EXPECT_EQ(open(admin_, "http://reader.attacker.example").second, 403);
    auto a = open(admin_, same);
    auto b = open(admin_, "");
    EXPECT_EQ(a.second, 101);
    EXPECT_EQ(b.second, 101);
    EXPECT_EQ(open(admin_, same).second, 429); // a third for this session
    // Another session gets one more, then the reader's cap.
    auto second = auth_->login("admin", kPassword, "127.0.0.1", web::Authenticator::Clock::now());
    ASSERT_TRUE(std::holds_alternative<web::LoginGrant>(second));
    auto c = open(std::get<web::LoginGrant>(second), same);
    EXPECT_EQ(c.second, 101);
    EXPECT_EQ(open(std::get<web::LoginGrant>(second), same).second, 503);
    EXPECT_EQ(server_->stats().viewers, 3U);
    // Viewers count as connections (the refused upgrades' sessions end once their answer is out).
    const auto settled = std::chrono::steady_clock::now() + std::chrono::seconds(5);
    while (server_->stats().active != 3U && std::chrono::steady_clock::now() < settled)
        std::this_thread::sleep_for(std::chrono::milliseconds(10));
    EXPECT_EQ(server_->stats().active, 3U);
    // One goes: its place is free.
    a.first->next_layer().close();
    const auto until = std::chrono::steady_clock::now() + std::chrono::seconds(5);
    while (server_->stats().viewers > 2 && std::chrono::steady_clock::now() < until)
        std::this_thread::sleep_for(std::chrono::milliseconds(10));
    EXPECT_EQ(open(admin_, same).second, 101);
    live_->stop();
}

// ---- the Authenticator ----

// An Authenticator over a new store (no account yet), hashing cheaply.
class AuthenticatorRules : public ::testing::Test {
  protected:
    void SetUp() override {
        auto opened = Store::open(dir_.file("fima.db"));
        ASSERT_TRUE(opened) << opened.error().message;
        store_ = std::move(*opened);
        options_.pbkdf2_iterations = 1000;
        auth_ = std::make_unique<web::Authenticator>(*store_, options_);
    }
    TempDir dir_;
    std::unique_ptr<Store> store_;
    web::AuthOptions options_;
    std::unique_ptr<web::Authenticator> auth_;
};

TEST_F(AuthenticatorRules, AGuessersBackOffSlowsItsAddressNotTheUsersOthers) {
    web::Authenticator& auth = *auth_;
    const auto now = web::Authenticator::Clock::now();
    ASSERT_TRUE(
        std::holds_alternative<web::LoginGrant>(auth.setup("admin", kPassword, auth.setupCode(), "10.0.0.1", now)));
    for (int i = 0; i < 10; ++i)
        static_cast<void>(auth.login("admin", "wrong password", "10.0.0.66", now));
    const auto blocked = auth.login("admin", kPassword, "10.0.0.66", now);
    ASSERT_TRUE(std::holds_alternative<web::LoginRefusal>(blocked));
    EXPECT_EQ(std::get<web::LoginRefusal>(blocked).status, http::status::too_many_requests);
    // The admin from its own address logs in at once.
    EXPECT_TRUE(std::holds_alternative<web::LoginGrant>(auth.login("admin", kPassword, "10.0.0.1", now)));
}

TEST_F(AuthenticatorRules, TheFirstSetupNeedsTheOneTimeCodeAndWrongCodesBackOff) {
    web::Authenticator& auth = *auth_;
    const std::string code = auth.setupCode();
    EXPECT_EQ(code.size(), 9U);
    EXPECT_EQ(code[4], '-');
    const auto now = web::Authenticator::Clock::now();
    for (int i = 0; i < 5; ++i) {
        const auto r = auth.setup("admin", kPassword, "AAAA-AAAA", "10.0.0.66", now);
        ASSERT_TRUE(std::holds_alternative<web::LoginRefusal>(r));
        const auto status = std::get<web::LoginRefusal>(r).status;
        EXPECT_TRUE(status == http::status::forbidden || status == http::status::too_many_requests) << i;
    }
    // Blocked from there, even with the right code; another address is not.
    const auto blocked = auth.setup("admin", kPassword, code, "10.0.0.66", now);
    ASSERT_TRUE(std::holds_alternative<web::LoginRefusal>(blocked));
    EXPECT_EQ(std::get<web::LoginRefusal>(blocked).status, http::status::too_many_requests);
    EXPECT_TRUE(std::holds_alternative<web::LoginGrant>(auth.setup("admin", kPassword, code, "10.0.0.1", now)));
    EXPECT_TRUE(auth.setupCode().empty());
    // A second authenticator on a store with an account has no code.
    web::Authenticator again(*store_, options_);
    EXPECT_TRUE(again.setupCode().empty());
}

TEST(EventThrottle, WritesTheFirstOfAKeyPerWindowAndCountsTheRest) {
    web::EventThrottle t({std::chrono::seconds(60), 3, 2});
    const auto t0 = web::EventThrottle::Clock::now();
    EXPECT_EQ(t.admit("a", t0), 0U);
    for (int i = 0; i < 100; ++i)
        EXPECT_FALSE(t.admit("a", t0 + std::chrono::seconds(1)));
    EXPECT_EQ(t.admit("b", t0), 0U);
    EXPECT_EQ(t.admit("a", t0 + std::chrono::seconds(61)), 100U); // the count of those held back
    // At most 3 in all per window: a third key, then a fourth, held back.
    const auto t1 = t0 + std::chrono::seconds(130);
    EXPECT_EQ(t.admit("c", t1), 0U);
    EXPECT_EQ(t.admit("d", t1), 0U);
    EXPECT_EQ(t.admit("e", t1), 0U);
    EXPECT_FALSE(t.admit("f", t1));
}

TEST(LogText, EscapesControlCharactersAndBoundsTheLength) {
    EXPECT_EQ(fima::logText("evil\nFAKE LOG LINE\r\x1b[31m"), "evil\\x0aFAKE LOG LINE\\x0d\\x1b[31m");
    EXPECT_EQ(fima::logText("caf\xc3\xa9"), "caf\xc3\xa9");
    const std::string long_name(60'000, 'a');
    const std::string cut = fima::logText(long_name, 64);
    EXPECT_EQ(cut, std::string(64, 'a') + "...(60000 bytes)");
    EXPECT_EQ(fima::logText(fima::logText("a\nb")), fima::logText("a\nb")); // idempotent
}

} // namespace
