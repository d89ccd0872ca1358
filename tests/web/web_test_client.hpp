// A small synchronous Beast client for the web UI's tests: one connection per request, a cookie
// jar for the session and CSRF cookies, raw requests for what a browser would never send.
#pragma once

#include <sys/socket.h>

#include <array>
#include <chrono>
#include <map>
#include <optional>
#include <string>

#include <boost/asio/connect.hpp>
#include <boost/asio/ip/tcp.hpp>
#include <boost/asio/read.hpp>
#include <boost/asio/write.hpp>
#include <boost/beast/core.hpp>
#include <boost/beast/http.hpp>
#include <nlohmann/json.hpp>

namespace fima::web::testing {

namespace beast = boost::beast;
namespace http = beast::http;
namespace asio = boost::asio;
using tcp = asio::ip::tcp;

// The administrator's password the web tests set up and log in with.
inline constexpr const char* kPassword = "correct horse";

// Beast's header fields may allocate when moved between allocators (never here: one allocator), so
// their move assignment is not noexcept and clang-tidy says Reply's could throw.
struct Reply { // NOLINT(bugprone-exception-escape)
    int status = 0;
    std::string body;
    http::response<http::string_body> message;
    [[nodiscard]] nlohmann::json json() const { return nlohmann::json::parse(body, nullptr, false); }
    [[nodiscard]] std::string error() const {
        const auto j = json();
        return j.is_object() && j.contains("error") && j["error"].is_string() ? j["error"].get<std::string>() : "";
    }
};

class WebClient {
  public:
    explicit WebClient(unsigned short port) : port_(port) {}

    // A request with the jar's cookies and, for state-changing methods, its CSRF token.
    Reply request(http::verb method, const std::string& target, const std::string& body = "",
                  const std::string& content_type = "application/json",
                  const std::map<std::string, std::string>& headers = {}) {
        http::request<http::string_body> req{method, target, 11};
        req.set(http::field::host, "127.0.0.1:" + std::to_string(port_));
        if (!body.empty() || method == http::verb::post || method == http::verb::put) {
            req.set(http::field::content_type, content_type);
            req.body() = body;
        }
        std::string cookie;
        for (const auto& [name, value] : cookies_)
            cookie += (cookie.empty() ? "" : "; ") + name + "=" + value;
        if (!cookie.empty()) req.set(http::field::cookie, cookie);
        if (send_csrf && cookies_.count("fima_csrf") != 0U) req.set("X-CSRF-Token", cookies_["fima_csrf"]);
        for (const auto& [name, value] : headers)
            req.set(name, value);
        req.prepare_payload();

        asio::io_context io;
        beast::tcp_stream stream(io);
        stream.connect(tcp::endpoint(asio::ip::make_address("127.0.0.1"), port_));
        stream.expires_after(std::chrono::seconds(20));
        http::write(stream, req);
        beast::flat_buffer buffer;
        Reply reply;
        http::response_parser<http::string_body> parser;
        parser.body_limit(std::uint64_t{64} * 1024 * 1024);
        http::read(stream, buffer, parser);
        reply.message = parser.release();
        reply.status = static_cast<int>(reply.message.result_int());
        reply.body = reply.message.body();
        const auto [first, last] = reply.message.equal_range(http::field::set_cookie);
        for (auto it = first; it != last; ++it)
            remember(std::string(it->value()));
        return reply;
    }
    Reply get(const std::string& target) { return request(http::verb::get, target); }
    Reply post(const std::string& target, const nlohmann::json& body) {
        return request(http::verb::post, target, body.dump());
    }
    Reply put(const std::string& target, const nlohmann::json& body) {
        return request(http::verb::put, target, body.dump());
    }
    Reply del(const std::string& target) { return request(http::verb::delete_, target); }

    // Bytes as they are, and what came back before the server closed (or `timeout`).
    std::string raw(const std::string& bytes, std::chrono::milliseconds timeout = std::chrono::seconds(5)) {
        asio::io_context io;
        beast::tcp_stream stream(io);
        stream.connect(tcp::endpoint(asio::ip::make_address("127.0.0.1"), port_));
        stream.expires_after(timeout);
        asio::write(stream, asio::buffer(bytes));
        std::string out;
        beast::error_code ec;
        char chunk[4096];
        for (;;) {
            const std::size_t n = stream.read_some(asio::buffer(chunk), ec);
            out.append(chunk, n);
            if (ec) break;
        }
        return out;
    }

    [[nodiscard]] std::string cookie(const std::string& name) const {
        const auto it = cookies_.find(name);
        return it == cookies_.end() ? "" : it->second;
    }
    void setCookie(const std::string& name, const std::string& value) { cookies_[name] = value; }
    void clearCookies() { cookies_.clear(); }
    [[nodiscard]] unsigned short port() const { return port_; }
    bool send_csrf = true;

  private:
    void remember(const std::string& set_cookie) {
        const auto eq = set_cookie.find('=');
        const auto semi = set_cookie.find(';');
        if (eq == std::string::npos) return;
        const std::string name = set_cookie.substr(0, eq);
        const std::string value =
            set_cookie.substr(eq + 1, semi == std::string::npos ? std::string::npos : semi - eq - 1);
        if (value.empty()) {
            cookies_.erase(name);
        } else {
            cookies_[name] = value;
        }
    }

    unsigned short port_;
    std::map<std::string, std::string> cookies_;
};

// What comes back on a raw connection `s` until the server closes it or `timeout` passes with
// nothing (a refusal, a redirect, a close without a word).
inline std::string readUntilClosed(tcp::socket& s, std::chrono::milliseconds timeout) {
    timeval tv{static_cast<time_t>(timeout.count() / 1000), static_cast<suseconds_t>((timeout.count() % 1000) * 1000)};
    ::setsockopt(s.native_handle(), SOL_SOCKET, SO_RCVTIMEO, &tv, sizeof tv);
    std::string out;
    std::array<char, 4096> chunk{};
    for (;;) {
        const ssize_t n = ::recv(s.native_handle(), chunk.data(), chunk.size(), 0);
        if (n <= 0) break;
        out.append(chunk.data(), static_cast<std::size_t>(n));
    }
    return out;
}

} // namespace fima::web::testing
