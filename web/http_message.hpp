// The HTTP messages the web UI's handlers take and give (Boost.Beast string bodies), and the
// helpers every handler uses to answer: JSON bodies, errors as {"error": message}, downloads.
// Thread-safety: value types and pure functions; reentrant.
#pragma once

#include <map>
#include <optional>
#include <string>
#include <string_view>

#include <boost/beast/http/message.hpp>
#include <boost/beast/http/string_body.hpp>
#include <nlohmann/json.hpp>

namespace fima::web {

namespace http = boost::beast::http;
using Request = http::request<http::string_body>;
using Response = http::response<http::string_body>;

// {"error": message} with `status`.
[[nodiscard]] Response errorResponse(http::status status, std::string_view message);
// `body` as application/json.
[[nodiscard]] Response jsonResponse(const nlohmann::json& body, http::status status = http::status::ok);
// Bytes to download as `filename` (Content-Disposition: attachment).
[[nodiscard]] Response fileResponse(std::string body, std::string_view content_type, std::string_view filename);

// "%41b+c" -> "Ab c" (a '+' is a space only in a query). Null for a malformed escape or a NUL.
[[nodiscard]] std::optional<std::string> percentDecode(std::string_view text, bool query);
// The query string's parameters (later ones win). Null when one does not decode.
[[nodiscard]] std::optional<std::map<std::string, std::string, std::less<>>> parseQuery(std::string_view query);
// The value of cookie `name` in the request's Cookie headers, or empty.
[[nodiscard]] std::string cookieValue(const Request& request, std::string_view name);
// `v` without the spaces and tabs at its ends (HTTP's optional whitespace around a header value).
[[nodiscard]] std::string_view trimOws(std::string_view v);
// Whether `a` and `b` are equal but for ASCII case (header tokens, host names, auth schemes).
[[nodiscard]] bool equalsFolded(std::string_view a, std::string_view b);

} // namespace fima::web
