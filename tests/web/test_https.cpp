// HTTPS on the web port (issue 25, docs/security.md "HTTPS"): a real HttpServer with a TLS context
// made by web/tls_certificate.hpp from a self-signed pair in a temporary folder, and the web API's
// login on it. Over TLS: pages with HSTS, cookies Secure, the live view's WebSocket (wss); on the
// same port in plain HTTP: a redirect to HTTPS whose Host was checked first; a client that never
// handshakes, or sends garbage, loses its slot; TLS 1.1 is refused. The certificate module alone:
// the self-signed pair made once and reused, a key of another certificate refused, dates warned of.
#include <gtest/gtest.h>

#include <sys/socket.h>
#include <sys/stat.h>

#include <openssl/evp.h>
#include <openssl/pem.h>
#include <openssl/ssl.h>
#include <openssl/x509v3.h>

#include <array>
#include <thread>

#include <boost/asio/executor_work_guard.hpp>
#include <boost/asio/ssl.hpp>
#include <boost/beast/core.hpp>
#include <boost/beast/http.hpp>
#include <boost/beast/ssl.hpp>
#include <boost/beast/websocket.hpp>

#include "server/store/store.hpp"
#include "tests/support/store_test_support.hpp"
#include "tests/support/strings.hpp"
#include "tests/web/web_test_client.hpp"
#include "web/authenticator.hpp"
#include "web/http_server.hpp"
#include "web/live_view.hpp"
#include "web/router.hpp"
#include "web/tls_certificate.hpp"
#include "web/web_api.hpp"

namespace {

namespace asio = boost::asio;
namespace ssl = asio::ssl;
namespace beast = boost::beast;
namespace http = beast::http;
namespace websocket = beast::websocket;
using fima::web::testing::readUntilClosed;
namespace web = fima::web;
using asio::ip::tcp;
using fima::server::Store;
using fima::server::testing::readFile;
using fima::server::testing::TempDir;
using fima::server::testing::writeFile;
using nlohmann::json;
using Clock = std::chrono::system_clock;

using fima::web::testing::kPassword;
constexpr const char* kPlantName = "reader-07.plant.example";

using fima::testing::contains;

// A made pair's files in `dir`/`name`/.
web::TlsFiles makePair(const TempDir& dir, const std::string& name, Clock::time_point now = Clock::now()) {
    web::TlsFiles files{dir.file(name + "/cert.pem"), dir.file(name + "/key.pem")};
    auto made = web::ensureSelfSignedPair(files, web::certificateNames({kPlantName}), now);
    EXPECT_TRUE(made.ok()) << (made ? "" : made.error().message);
    return files;
}

struct TlsReply { // NOLINT(bugprone-exception-escape): Beast's message is moved by its own rules; a test object
    int status = 0;
    http::response<http::string_body> message;
    std::vector<std::string> cookies; // Set-Cookie values
};

class HttpsTest : public ::testing::Test {
  protected:
    void SetUp() override {
        auto opened = Store::open(dir_.file("fima.db"));
        ASSERT_TRUE(opened) << opened.error().message;
        store_ = std::move(*opened);
        web::AuthOptions ao;
        ao.pbkdf2_iterations = 1000;
        auth_ = std::make_unique<web::Authenticator>(*store_, ao);
        live_ = std::make_unique<web::LiveView>(bus_, web::LiveViewOptions{});
        web::WebBackend b;
        b.store = store_.get();
        b.bus = &bus_;
        b.live = live_.get();
        b.version = "test";
        b.status = [] { return json{{"fps", 60.0}}; };
        api_ = std::make_unique<web::WebApi>(std::move(b), *auth_);
        router_ = std::make_unique<web::Router>(*auth_);
        api_->addRoutes(*router_);

        files_ = web::selfSignedFiles(dir_.file("fima.db"));
        auto made = web::ensureSelfSignedPair(files_, web::certificateNames({kPlantName}), Clock::now());
        ASSERT_TRUE(made.ok()) << made.error().message;
        auto identity = web::loadTlsIdentity(files_, Clock::now());
        ASSERT_TRUE(identity.ok()) << identity.error().message;
        auto context = web::makeTlsContext(*identity);
        ASSERT_TRUE(context.ok()) << context.error().message;

        web::HttpServerOptions o;
        o.tls = *context;
        o.header_timeout = std::chrono::milliseconds(600);
        o.host_names = {kPlantName};
        server_ = std::make_unique<web::HttpServer>(io_, *router_, live_.get(),
                                                    tcp::endpoint(asio::ip::make_address("127.0.0.1"), 0), o);
        ASSERT_TRUE(server_->start());
        live_->start();
        io_thread_ = std::thread([this] { io_.run(); });
    }

    void TearDown() override {
        if (server_) server_->stop();
        if (live_) live_->stop();
        work_.reset();
        io_.stop();
        if (io_thread_.joinable()) io_thread_.join();
    }

    [[nodiscard]] unsigned short port() const { return server_->localEndpoint().port(); }
    [[nodiscard]] std::string host() const { return "127.0.0.1:" + std::to_string(port()); }

    // A client context that trusts the reader's self-signed certificate alone and checks that it
    // names 127.0.0.1, as a browser that was given it would.
    [[nodiscard]] ssl::context clientContext() const {
        ssl::context ctx(ssl::context::tls_client);
        ctx.load_verify_file(files_.certificate);
        ctx.set_verify_mode(ssl::verify_peer);
        X509_VERIFY_PARAM_set1_ip_asc(SSL_CTX_get0_param(ctx.native_handle()), "127.0.0.1");
        return ctx;
    }

    TlsReply tlsRequest(http::verb method, const std::string& target, const std::string& body = "",
                        const std::string& cookie = "") {
        asio::io_context io;
        auto ctx = clientContext();
        beast::ssl_stream<beast::tcp_stream> stream(io, ctx);
        beast::get_lowest_layer(stream).connect(tcp::endpoint(asio::ip::make_address("127.0.0.1"), port()));
        beast::get_lowest_layer(stream).expires_after(std::chrono::seconds(20));
        stream.handshake(ssl::stream_base::client);
        http::request<http::string_body> req{method, target, 11};
        req.set(http::field::host, host());
        if (!cookie.empty()) req.set(http::field::cookie, cookie);
        if (!body.empty()) {
            req.set(http::field::content_type, "application/json");
            req.body() = body;
        }
        req.prepare_payload();
        http::write(stream, req);
        beast::flat_buffer buffer;
        TlsReply reply;
        http::read(stream, buffer, reply.message);
        reply.status = static_cast<int>(reply.message.result_int());
        for (auto [it, end] = reply.message.equal_range(http::field::set_cookie); it != end; ++it)
            reply.cookies.emplace_back(it->value());
        beast::error_code ec;
        stream.shutdown(ec); // the server's close_notify, or its close
        return reply;
    }

    // A connection to the port.
    tcp::socket connect() {
        tcp::socket s(client_io_);
        s.connect(tcp::endpoint(asio::ip::make_address("127.0.0.1"), port()));
        return s;
    }

    std::string plain(const std::string& request) {
        auto s = connect();
        asio::write(s, asio::buffer(request));
        return readUntilClosed(s, std::chrono::seconds(5));
    }

    // Until every session has ended (a closed connection's slot is free), or 5 s.
    bool settles() const {
        const auto until = std::chrono::steady_clock::now() + std::chrono::seconds(5);
        while (server_->stats().active != 0 && std::chrono::steady_clock::now() < until)
            std::this_thread::sleep_for(std::chrono::milliseconds(10));
        return server_->stats().active == 0;
    }

    // The first admin, set up over TLS: its cookies as a Cookie header.
    std::string setUpAdmin(TlsReply* reply = nullptr) {
        TlsReply r = tlsRequest(http::verb::post, "/api/auth/setup",
                                json{{"user", "admin"}, {"password", kPassword}, {"code", auth_->setupCode()}}.dump());
        EXPECT_EQ(r.status, 201) << r.message.body();
        std::string cookie;
        for (const auto& c : r.cookies)
            cookie += (cookie.empty() ? "" : "; ") + c.substr(0, c.find(';'));
        if (reply != nullptr) *reply = std::move(r);
        return cookie;
    }

    TempDir dir_;
    web::TlsFiles files_;
    std::unique_ptr<Store> store_;
    std::unique_ptr<web::Authenticator> auth_;
    fima::server::ResultBus bus_;
    std::unique_ptr<web::LiveView> live_;
    std::unique_ptr<web::WebApi> api_;
    std::unique_ptr<web::Router> router_;
    asio::io_context io_;
    asio::io_context client_io_;
    asio::executor_work_guard<asio::io_context::executor_type> work_ = asio::make_work_guard(io_);
    std::unique_ptr<web::HttpServer> server_;
    std::thread io_thread_;
};

TEST_F(HttpsTest, ServesPagesOverTlsWithHsts) {
    const TlsReply page = tlsRequest(http::verb::get, "/");
    EXPECT_EQ(page.status, 200);
    EXPECT_EQ(page.message["Strict-Transport-Security"], "max-age=31536000");
    EXPECT_TRUE(contains(page.message.body(), "<html")) << page.message.body().substr(0, 200);
    // An error over TLS has it too (every response does).
    EXPECT_EQ(tlsRequest(http::verb::get, "/api/nothing-here").message["Strict-Transport-Security"],
              "max-age=31536000");
}

TEST_F(HttpsTest, TheSessionCookiesAreSecureOverTls) {
    TlsReply setup;
    const std::string cookie = setUpAdmin(&setup);
    ASSERT_EQ(setup.cookies.size(), 2U);
    for (const auto& c : setup.cookies) {
        EXPECT_TRUE(contains(c, "; Secure")) << c;
        EXPECT_TRUE(contains(c, "SameSite=Strict")) << c;
    }
    const auto session = std::find_if(setup.cookies.begin(), setup.cookies.end(),
                                      [](const std::string& c) { return c.starts_with("fima_session="); });
    ASSERT_NE(session, setup.cookies.end());
    EXPECT_TRUE(contains(*session, "HttpOnly")) << *session;
    // The session works over TLS.
    const TlsReply state = tlsRequest(http::verb::get, "/api/auth/state", "", cookie);
    EXPECT_EQ(state.status, 200);
    EXPECT_TRUE(contains(state.message.body(), "admin")) << state.message.body();
}

TEST_F(HttpsTest, TheLiveViewWebSocketRunsOverTls) {
    const std::string cookie = setUpAdmin();
    asio::io_context io;
    auto ctx = clientContext();
    websocket::stream<beast::ssl_stream<beast::tcp_stream>> ws(io, ctx);
    beast::get_lowest_layer(ws).connect(tcp::endpoint(asio::ip::make_address("127.0.0.1"), port()));
    beast::get_lowest_layer(ws).expires_after(std::chrono::seconds(10));
    ws.next_layer().handshake(ssl::stream_base::client);
    ws.set_option(websocket::stream_base::decorator([&](websocket::request_type& req) {
        req.set(http::field::cookie, cookie);
        req.set(http::field::origin, "https://" + host());
    }));
    websocket::response_type res;
    beast::error_code ec;
    ws.handshake(res, host(), "/api/live", ec);
    EXPECT_FALSE(ec) << ec.message();
    EXPECT_EQ(res.result_int(), 101U);
    const auto until = std::chrono::steady_clock::now() + std::chrono::seconds(5);
    while (server_->stats().viewers != 1 && std::chrono::steady_clock::now() < until)
        std::this_thread::sleep_for(std::chrono::milliseconds(10));
    EXPECT_EQ(server_->stats().viewers, 1U);
    // Another site's page is refused as over plain HTTP.
    websocket::stream<beast::ssl_stream<beast::tcp_stream>> other(io, ctx);
    beast::get_lowest_layer(other).connect(tcp::endpoint(asio::ip::make_address("127.0.0.1"), port()));
    beast::get_lowest_layer(other).expires_after(std::chrono::seconds(10));
    other.next_layer().handshake(ssl::stream_base::client);
    other.set_option(websocket::stream_base::decorator([&](websocket::request_type& req) {
        req.set(http::field::cookie, cookie);
        req.set(http::field::origin, "https://reader.attacker.example");
    }));
    websocket::response_type refused;
    other.handshake(refused, host(), "/api/live", ec);
    EXPECT_EQ(refused.result_int(), 403U);
    ws.close(websocket::close_code::normal, ec);
}

TEST_F(HttpsTest, PlainHttpIsRedirectedToHttpsAndAHostileHostIsNotReflected) {
    const std::string p = std::to_string(port());
    const std::string redirect = plain("GET /live?camera=1 HTTP/1.1\r\nHost: " + host() + "\r\n\r\n");
    EXPECT_TRUE(redirect.starts_with("HTTP/1.1 308")) << redirect;
    EXPECT_TRUE(contains(redirect, "Location: https://127.0.0.1:" + p + "/live?camera=1\r\n")) << redirect;
    EXPECT_FALSE(contains(redirect, "Strict-Transport-Security")) << redirect; // meaningless over HTTP
    // A configured name, and a Host with another port: this port, the name as checked.
    const std::string named = plain("POST /api/auth/login HTTP/1.1\r\nHost: " + std::string(kPlantName) +
                                    ":80\r\nContent-Length: 2\r\n\r\n{}");
    EXPECT_TRUE(named.starts_with("HTTP/1.1 308")) << named;
    EXPECT_TRUE(contains(named, "Location: https://" + std::string(kPlantName) + ":" + p + "/api/auth/login\r\n"))
        << named;
    // A Host that is not this reader is refused, and not echoed anywhere.
    for (const std::string& bad : std::vector<std::string>{"reader.attacker.example", "reader.attacker.example:" + p,
                                                           "127.0.0.1.attacker.example"}) {
        const std::string hostile = plain("GET / HTTP/1.1\r\nHost: " + bad + "\r\n\r\n");
        EXPECT_TRUE(hostile.starts_with("HTTP/1.1 400")) << hostile;
        EXPECT_FALSE(contains(hostile, "attacker")) << hostile;
        EXPECT_FALSE(contains(hostile, "Location")) << hostile;
    }
    // No Host, or two: 400 as without TLS.
    EXPECT_TRUE(plain("GET / HTTP/1.1\r\n\r\n").starts_with("HTTP/1.1 400"));
    EXPECT_TRUE(
        plain("GET / HTTP/1.1\r\nHost: " + host() + "\r\nHost: " + host() + "\r\n\r\n").starts_with("HTTP/1.1 400"));
    EXPECT_EQ(server_->stats().redirected, 2U);
}

TEST_F(HttpsTest, AClientThatNeverHandshakesLosesItsSlotAtTheHeaderDeadline) {
    auto silent = connect();
    auto half = connect(); // the first bytes of a ClientHello, then nothing
    asio::write(half, asio::buffer(std::string("\x16\x03\x01", 3)));
    const auto t0 = std::chrono::steady_clock::now();
    EXPECT_EQ(readUntilClosed(silent, std::chrono::seconds(5)), "");
    EXPECT_EQ(readUntilClosed(half, std::chrono::seconds(5)), "");
    EXPECT_LT(std::chrono::steady_clock::now() - t0, std::chrono::seconds(4)); // 0.6 s, not the 5 s bound
    EXPECT_TRUE(settles());
    EXPECT_GE(server_->stats().timeouts, 2U);
    EXPECT_EQ(tlsRequest(http::verb::get, "/").status, 200); // served meanwhile and after
}

TEST_F(HttpsTest, GarbageInsteadOfAClientHelloIsClosedAndTheServerServesOn) {
    // A record header of a handshake, then no handshake: the TLS session fails and closes.
    auto s = connect();
    // A record header and a ClientHello's type and length, as Beast's detector looks for, then junk.
    std::string junk("\x16\x03\x01\x00\x40\x01\x00\x00\x3c", 9);
    junk.append(60, '\x7f');
    asio::write(s, asio::buffer(junk));
    const std::string answer = readUntilClosed(s, std::chrono::seconds(5));
    EXPECT_FALSE(contains(answer, "HTTP/1.1")) << answer; // at most a TLS alert
    // Bytes that are neither TLS nor HTTP: one line of why, in clear text, and closed.
    const std::string binary = plain(std::string("\x00\xff\xfe\x01\r\n\r\n", 8));
    EXPECT_TRUE(binary.empty() || binary.starts_with("HTTP/1.1 400")) << binary;
    EXPECT_TRUE(settles());
    EXPECT_GE(server_->stats().tls_failed, 1U);
    EXPECT_EQ(tlsRequest(http::verb::get, "/").status, 200);
}

TEST_F(HttpsTest, TlsBefore12IsRefused) {
    asio::io_context io;
    ssl::context ctx(ssl::context::tls_client);
    // The client would speak TLS 1.1 only (its own floor lowered, so that the refusal is the reader's).
    SSL_CTX_set_security_level(ctx.native_handle(), 0);
    SSL_CTX_set_min_proto_version(ctx.native_handle(), TLS1_1_VERSION);
    SSL_CTX_set_max_proto_version(ctx.native_handle(), TLS1_1_VERSION);
    ctx.set_verify_mode(ssl::verify_none);
    beast::ssl_stream<beast::tcp_stream> stream(io, ctx);
    beast::get_lowest_layer(stream).connect(tcp::endpoint(asio::ip::make_address("127.0.0.1"), port()));
    beast::get_lowest_layer(stream).expires_after(std::chrono::seconds(10));
    beast::error_code ec;
    stream.handshake(ssl::stream_base::client, ec);
    EXPECT_TRUE(ec);
    // TLS 1.2 is taken.
    ssl::context ctx12(ssl::context::tls_client);
    SSL_CTX_set_max_proto_version(ctx12.native_handle(), TLS1_2_VERSION);
    ctx12.set_verify_mode(ssl::verify_none);
    beast::ssl_stream<beast::tcp_stream> stream12(io, ctx12);
    beast::get_lowest_layer(stream12).connect(tcp::endpoint(asio::ip::make_address("127.0.0.1"), port()));
    beast::get_lowest_layer(stream12).expires_after(std::chrono::seconds(10));
    stream12.handshake(ssl::stream_base::client, ec);
    EXPECT_FALSE(ec) << ec.message();
}

// ---- the certificate module alone ----

TEST(TlsCertificate, TheSelfSignedPairIsMadeOnceAndReused) {
    TempDir dir;
    const web::TlsFiles files = web::selfSignedFiles(dir.file("fima.db"));
    EXPECT_EQ(files.certificate, dir.file("tls/cert.pem"));
    EXPECT_EQ(files.key, dir.file("tls/key.pem"));
    const auto names = web::certificateNames({"reader-07", kPlantName, "bad name!", "192.168.10.7", "READER-07"});
    EXPECT_EQ(names,
              (std::vector<std::string>{"reader-07", kPlantName, "192.168.10.7", "localhost", "127.0.0.1", "::1"}));
    const auto now = Clock::now();
    auto made = web::ensureSelfSignedPair(files, names, now);
    ASSERT_TRUE(made.ok()) << made.error().message;
    EXPECT_TRUE(*made);
    const std::string cert = readFile(files.certificate);
    const std::string key = readFile(files.key);
    struct stat st {};
    ASSERT_EQ(::stat(files.key.c_str(), &st), 0);
    EXPECT_EQ(st.st_mode & 0777, 0600U);
    ASSERT_EQ(::stat(dir.file("tls").c_str(), &st), 0);
    EXPECT_EQ(st.st_mode & 0777, 0700U);
    // Again: kept as it is.
    made = web::ensureSelfSignedPair(files, names, now + std::chrono::hours(1));
    ASSERT_TRUE(made.ok());
    EXPECT_FALSE(*made);
    EXPECT_EQ(readFile(files.certificate), cert);
    EXPECT_EQ(readFile(files.key), key);

    auto identity = web::loadTlsIdentity(files, now);
    ASSERT_TRUE(identity.ok()) << identity.error().message;
    EXPECT_TRUE(identity->warnings.empty());
    EXPECT_TRUE(contains(identity->subject, "CN=reader-07")) << identity->subject;
    EXPECT_EQ(identity->fingerprint_sha256.size(), 32U * 3 - 1);
    const auto days = std::chrono::duration_cast<std::chrono::hours>(identity->not_after - identity->not_before) / 24;
    EXPECT_EQ(days.count(), 3650);
    // EC P-256, and every name in its subjectAltName.
    BIO* bio = BIO_new_mem_buf(cert.data(), static_cast<int>(cert.size()));
    X509* x = PEM_read_bio_X509(bio, nullptr, nullptr, nullptr);
    BIO_free(bio);
    ASSERT_NE(x, nullptr);
    EVP_PKEY* pub = X509_get0_pubkey(x);
    EXPECT_EQ(EVP_PKEY_get_base_id(pub), EVP_PKEY_EC);
    EXPECT_EQ(EVP_PKEY_get_bits(pub), 256);
    EXPECT_EQ(X509_check_host(x, kPlantName, 0, 0, nullptr), 1);
    EXPECT_EQ(X509_check_host(x, "localhost", 0, 0, nullptr), 1);
    EXPECT_EQ(X509_check_ip_asc(x, "127.0.0.1", 0), 1);
    EXPECT_EQ(X509_check_ip_asc(x, "192.168.10.7", 0), 1);
    EXPECT_NE(X509_check_host(x, "reader.attacker.example", 0, 0, nullptr), 1);
    X509_free(x);
    EXPECT_TRUE(web::makeTlsContext(*identity).ok());
}

TEST(TlsCertificate, AKeyOfAnotherCertificateIsRefusedWithAClearMessage) {
    TempDir dir;
    const auto a = makePair(dir, "a");
    const auto b = makePair(dir, "b");
    auto mixed = web::loadTlsIdentity({a.certificate, b.key}, Clock::now());
    ASSERT_FALSE(mixed.ok());
    EXPECT_TRUE(contains(mixed.error().message, "does not belong to the certificate")) << mixed.error().message;
    EXPECT_TRUE(contains(mixed.error().message, b.key)) << mixed.error().message;
    // Missing, not PEM, an encrypted key: each said, the file named.
    auto missing = web::loadTlsIdentity({dir.file("none.pem"), a.key}, Clock::now());
    ASSERT_FALSE(missing.ok());
    EXPECT_TRUE(contains(missing.error().message, "cannot be read")) << missing.error().message;
    writeFile(dir.file("text.pem"), "not a certificate\n");
    auto text = web::loadTlsIdentity({dir.file("text.pem"), a.key}, Clock::now());
    ASSERT_FALSE(text.ok());
    EXPECT_TRUE(contains(text.error().message, "is not a PEM certificate")) << text.error().message;
    auto key_as_cert = web::loadTlsIdentity({a.certificate, a.certificate}, Clock::now());
    ASSERT_FALSE(key_as_cert.ok());
    EXPECT_TRUE(contains(key_as_cert.error().message, "is not an unencrypted PEM private key"))
        << key_as_cert.error().message;
    // Its own key is taken.
    EXPECT_TRUE(web::loadTlsIdentity(a, Clock::now()).ok());
}

TEST(TlsCertificate, ExpiredAndNotYetValidCertificatesAndReadableKeysAreWarnedOf) {
    TempDir dir;
    const auto now = Clock::now();
    const auto old = makePair(dir, "old", now - std::chrono::hours(24 * 3651));
    auto expired = web::loadTlsIdentity(old, now);
    ASSERT_TRUE(expired.ok()) << expired.error().message; // served all the same: the plant decides
    ASSERT_EQ(expired->warnings.size(), 1U);
    EXPECT_TRUE(contains(expired->warnings[0], "expired on")) << expired->warnings[0];
    const auto future = makePair(dir, "future", now + std::chrono::hours(48));
    auto early = web::loadTlsIdentity(future, now);
    ASSERT_TRUE(early.ok());
    ASSERT_EQ(early->warnings.size(), 1U);
    EXPECT_TRUE(contains(early->warnings[0], "not valid before")) << early->warnings[0];
    const auto ending = makePair(dir, "ending", now - std::chrono::hours(24 * 3640));
    auto soon = web::loadTlsIdentity(ending, now);
    ASSERT_TRUE(soon.ok());
    ASSERT_EQ(soon->warnings.size(), 1U);
    EXPECT_TRUE(contains(soon->warnings[0], "expires on")) << soon->warnings[0];
    // A key others may read: said too.
    // Made at the `now` it is checked at: a pair made a second later is "not valid before" then
    // (TSan's slow run once took that second).
    const auto shared = makePair(dir, "shared", now);
    ASSERT_EQ(::chmod(shared.key.c_str(), 0644), 0);
    auto readable = web::loadTlsIdentity(shared, now);
    ASSERT_TRUE(readable.ok());
    ASSERT_EQ(readable->warnings.size(), 1U);
    EXPECT_TRUE(contains(readable->warnings[0], "can be read by other users (mode 0644)")) << readable->warnings[0];
}

} // namespace
