// libFuzzer target: arbitrary bytes as what a browser sends to the web UI's port, read with the
// server's limits and answered by the router and every handler of docs/http-api.md
// (web::answerBytes: the session's steps without a socket) over a store in a temporary folder.
// The first byte picks the store: even, a first start (no account: setup and login are open);
// odd, an admin is set up and "@S" and "@C" in the input stand for its session token and CSRF
// token, so that the fuzzer reaches the admin's handlers (settings, users, restore, markers,
// calibrations, the wizard's uploads). Each input gets a new store: a crash replays alone.
// Beyond the sanitizers' checks it aborts when
// - a response does not serialise to one well-formed HTTP/1.1 response that parses back with
//   the same status and body, or has no Content-Length or a wrong one;
// - a response is 5xx (a handler failed on what a client sent: input must be a 4xx);
// - a 4xx response (but to a HEAD) is not a JSON {"error": "..."} with a message;
// - bytes that do not start with a request line and header that parse get anything but one 400
//   or 431 (or nothing, when they end before the header does);
// - a state-changing request without the admin's tokens changed something an admin sees.
#include <cstddef>
#include <cstdint>
#include <cstdlib>
#include <filesystem>
#include <memory>
#include <sstream>
#include <string>
#include <string_view>

#include <boost/beast/http.hpp>
#include <nlohmann/json.hpp>
#include <opencv2/core/utility.hpp>
#include <unistd.h>

#include "server/store/store.hpp"
#include "web/authenticator.hpp"
#include "web/http_server.hpp"
#include "web/router.hpp"
#include "web/web_api.hpp"

namespace http = boost::beast::http;
namespace web = fima::web;

namespace {

void check(bool ok) {
    if (!ok) std::abort();
}

std::string replaceAll(std::string text, std::string_view from, const std::string& to) {
    for (std::size_t at = text.find(from); at != std::string::npos; at = text.find(from, at + to.size()))
        text.replace(at, from.size(), to);
    return text;
}

// Does `bytes` start with a request line and header that Beast parses (whatever follows)? No body
// limit, as the server reads a header: a Content-Length past Beast's 1 MiB default is the route's
// to refuse (413, or 401/403 first), not a malformed header.
bool headerParses(std::string_view bytes) {
    http::request_parser<http::empty_body> p;
    p.header_limit(web::HttpServerOptions{}.header_limit);
    p.body_limit(boost::none);
    p.eager(false);
    boost::beast::error_code ec;
    p.put(boost::asio::buffer(bytes.data(), bytes.size()), ec);
    return !ec && p.is_header_done();
}

void checkResponse(const web::HttpExchange& x) {
    const auto& res = x.response;
    const unsigned status = res.result_int();
    check(status >= 100 && status < 500); // never 5xx for what a client sent
    check(res.version() == 11);
    // Serialised as the server writes it, parsed back as a browser reads it.
    std::ostringstream wire;
    wire << res;
    const std::string text = wire.str();
    http::response_parser<http::string_body> parser;
    parser.skip(x.head);
    parser.eager(true); // the body in the same put() as the header (else put() stops after it)
    parser.body_limit(std::size_t{256} << 20);
    boost::beast::error_code ec;
    const std::size_t used = parser.put(boost::asio::buffer(text), ec);
    check(!ec && parser.is_done() && used == text.size());
    check(parser.get().result_int() == status);
    check(parser.content_length().has_value());
    if (!x.head) check(parser.get().body() == res.body());
    if (status >= 400 && !x.head) {
        const auto body = nlohmann::json::parse(res.body(), nullptr, false);
        check(body.is_object() && body.contains("error") && body["error"].is_string() &&
              !body["error"].get<std::string>().empty());
    }
}

struct Fixture {
    explicit Fixture(bool admin) {
        auto opened = fima::server::Store::open(path);
        check(opened.ok());
        store = std::move(*opened);
        web::AuthOptions ao;
        ao.pbkdf2_iterations = 1000; // a login per input: the default's cost would be the whole run
        auth = std::make_unique<web::Authenticator>(*store, ao);
        web::WebBackend b;
        b.store = store.get();
        b.stream = "sim";
        b.version = "fuzz";
        b.status = [] { return nlohmann::json{{"fps", 60.0}}; };
        api = std::make_unique<web::WebApi>(std::move(b), *auth);
        router = std::make_unique<web::Router>(*auth);
        api->addRoutes(*router);
        if (admin) {
            auto outcome =
                auth->setup("admin", "correct horse", auth->setupCode(), "127.0.0.1", web::Authenticator::Clock::now());
            const auto* grant = std::get_if<web::LoginGrant>(&outcome);
            check(grant != nullptr);
            token = grant->session_token;
            csrf = grant->principal.csrf_token;
        }
    }
    ~Fixture() {
        router.reset();
        api.reset();
        auth.reset();
        store.reset();
        for (const char* suffix : {"", "-wal", "-shm", "-journal"})
            std::filesystem::remove(path + suffix);
    }
    Fixture(const Fixture&) = delete;
    Fixture& operator=(const Fixture&) = delete;
    Fixture(Fixture&&) = delete;
    Fixture& operator=(Fixture&&) = delete;

    // What a state-changing request could have changed, as the admin sees it.
    [[nodiscard]] std::string state() const {
        auto settings = store->settings();
        auto users = store->users();
        auto markers = store->markers();
        auto calibrations = store->calibrations();
        std::string s = settings ? nlohmann::json(*settings).dump() : "?";
        s += users ? std::to_string(users->size()) : "?";
        s += markers ? std::to_string(markers->size()) : "?";
        s += calibrations ? std::to_string(calibrations->size()) : "?";
        return s;
    }

    std::string path =
        (std::filesystem::temp_directory_path() / ("fima-fuzz-http-" + std::to_string(::getpid()) + ".db")).string();
    std::unique_ptr<fima::server::Store> store;
    std::unique_ptr<web::Authenticator> auth;
    std::unique_ptr<web::WebApi> api;
    std::unique_ptr<web::Router> router;
    std::string token, csrf;
};

} // namespace

extern "C" int LLVMFuzzerInitialize(int* /*argc*/, char*** /*argv*/) {
    cv::setNumThreads(0); // the wizard's detection on this thread: no pool to leak or race
    return 0;
}

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
    if (size == 0) return 0;
    const bool admin = (data[0] & 1U) != 0;
    std::string bytes(reinterpret_cast<const char*>(data) + 1, size - 1);
    Fixture f(admin);
    const bool authorised = admin && bytes.find("@S") != std::string::npos;
    if (admin) bytes = replaceAll(replaceAll(std::move(bytes), "@S", f.token), "@C", f.csrf);
    const std::string before = admin ? f.state() : std::string();

    web::HttpServerOptions options;
    options.host_names = {"reader"}; // the seeds' Host (tests/fuzz/make_seeds.py)
    const auto exchanges = web::answerBytes(*f.router, bytes, options, false);
    for (const auto& x : exchanges)
        checkResponse(x);
    if (!headerParses(bytes)) {
        check(exchanges.size() <= 1);
        if (!exchanges.empty()) {
            const unsigned status = exchanges[0].response.result_int();
            check(status == 400 || status == 431);
        }
    }
    // Without the session, nothing an admin sees may change (a first start's setup aside).
    if (admin && !authorised) check(f.state() == before);
    return 0;
}
