#include "server/fleet/mqtt_names.hpp"

#include <arpa/inet.h>

#include <algorithm>
#include <charconv>

namespace fima::fleet {
namespace {

// At most 64 characters of something the user gave, for an error message.
std::string shown(std::string_view s) {
    std::string out;
    for (const char c : s.substr(0, 64))
        out += (static_cast<unsigned char>(c) < 0x20 || c == 0x7f) ? '?' : c;
    return s.size() > 64 ? out + "..." : out;
}

bool dnsName(std::string_view host) {
    if (host.empty() || host.size() > 253 || host.front() == '-' || host.front() == '.') return false;
    return std::all_of(host.begin(), host.end(), [](char c) {
        return (c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z') || (c >= '0' && c <= '9') || c == '-' || c == '.';
    });
}

// The length of the UTF-8 sequence that starts with `lead`, 0 when it cannot start one.
std::size_t utf8Length(unsigned char lead) {
    if (lead < 0x80) return 1;
    if ((lead & 0xE0) == 0xC0) return lead >= 0xC2 ? 2 : 0;
    if ((lead & 0xF0) == 0xE0) return 3;
    if ((lead & 0xF8) == 0xF0) return lead <= 0xF4 ? 4 : 0;
    return 0;
}

// Whether `s` is valid UTF-8 (the structure: lead and continuation bytes).
bool validUtf8(std::string_view s) {
    for (std::size_t i = 0; i < s.size();) {
        const std::size_t n = utf8Length(static_cast<unsigned char>(s[i]));
        if (n == 0 || i + n > s.size()) return false;
        for (std::size_t k = 1; k < n; ++k)
            if ((static_cast<unsigned char>(s[i + k]) & 0xC0) != 0x80) return false;
        i += n;
    }
    return true;
}

bool forbiddenInId(unsigned char c) { return c <= 0x20 || c == 0x7f || c == '+' || c == '/' || c == '#'; }

} // namespace

std::string BrokerUrl::endpoint() const {
    const bool v6 = host.find(':') != std::string::npos;
    return (v6 ? "[" + host + "]" : host) + ":" + std::to_string(port);
}

Expected<BrokerUrl> parseBrokerUrl(std::string_view url) {
    // A password given in the URL is never echoed.
    std::string echo = shown(url);
    if (const auto at = url.rfind('@'); at != std::string_view::npos) {
        const auto scheme = url.find("://");
        echo = shown(std::string(url.substr(0, scheme == std::string_view::npos ? 0 : scheme + 3)) + "...@" +
                     std::string(url.substr(at + 1)));
    }
    const auto refuse = [&](const std::string& why) {
        return invalidArgument("'" + echo + "' is not a broker URL (" + why +
                               "): expected mqtt://host[:port] or mqtts://host[:port]");
    };
    if (url.size() > kMaxBrokerUrl) return refuse("longer than 255 characters");
    BrokerUrl b;
    std::string_view rest;
    if (url.starts_with("mqtt://")) {
        rest = url.substr(7);
    } else if (url.starts_with("mqtts://")) {
        b.tls = true;
        b.port = kMqttsPort;
        rest = url.substr(8);
    } else {
        return refuse("the scheme must be mqtt or mqtts");
    }
    if (rest.find('@') != std::string_view::npos)
        return refuse("no credentials in the URL: set mqtt.username and mqtt.password_file");
    if (!rest.empty() && rest.back() == '/') rest.remove_suffix(1); // mqtt://host/ is common
    if (rest.find_first_of("/?#") != std::string_view::npos) return refuse("no path or query");
    std::string_view host = rest;
    std::string_view port;
    if (rest.starts_with("[")) {
        const auto close = rest.find(']');
        if (close == std::string_view::npos) return refuse("an unclosed '['");
        host = rest.substr(1, close - 1);
        const std::string_view after = rest.substr(close + 1);
        if (!after.empty()) {
            if (after.front() != ':') return refuse("text after the address");
            port = after.substr(1);
        }
        unsigned char buffer[16];
        if (inet_pton(AF_INET6, std::string(host).c_str(), buffer) != 1) return refuse("not an IPv6 address");
    } else {
        const auto colon = rest.rfind(':');
        if (colon != std::string_view::npos) {
            host = rest.substr(0, colon);
            port = rest.substr(colon + 1);
        }
        if (!dnsName(host)) return refuse(host.empty() ? "no host" : "not a host name or IPv4 address");
    }
    const bool port_given = !port.empty() || (!rest.empty() && rest.back() == ':');
    if (port_given) {
        int value = 0;
        const auto [end, ec] = std::from_chars(port.data(), port.data() + port.size(), value);
        if (port.empty() || ec != std::errc() || end != port.data() + port.size() || value < 1 || value > 65535)
            return refuse("the port must be a number from 1 to 65535");
        b.port = value;
    }
    b.host = std::string(host);
    return b;
}

Status checkSparkplugId(std::string_view id, std::string_view what) {
    const std::string name(what);
    if (id.empty()) return invalidArgument(name + " is empty");
    if (id.size() > kMaxSparkplugId) return invalidArgument(name + " is longer than 64 bytes");
    if (!validUtf8(id)) return invalidArgument(name + " is not valid UTF-8");
    for (const char c : id) {
        if (forbiddenInId(static_cast<unsigned char>(c)))
            return invalidArgument(name + " '" + shown(id) +
                                   "' holds a character Sparkplug forbids in ids (+ / # space or a control character)");
    }
    return Done{};
}

std::string sanitizeSparkplugId(std::string_view text) {
    std::string out;
    for (std::size_t i = 0; i < text.size();) {
        const auto lead = static_cast<unsigned char>(text[i]);
        std::size_t n = utf8Length(lead);
        bool valid = n > 0 && i + n <= text.size();
        for (std::size_t k = 1; valid && k < n; ++k)
            valid = (static_cast<unsigned char>(text[i + k]) & 0xC0) == 0x80;
        if (!valid) n = 1; // a stray byte: replaced
        const std::string_view piece = text.substr(i, n);
        const std::string replacement = valid && !(n == 1 && forbiddenInId(lead)) ? std::string(piece) : "_";
        if (out.size() + replacement.size() > kMaxSparkplugId) break;
        out += replacement;
        i += n;
    }
    return out.empty() ? "reader" : out;
}

Status checkClientId(std::string_view id) {
    if (id.empty() || id.size() > kMaxClientId) return invalidArgument("an MQTT client id has 1-64 characters");
    const bool printable = std::all_of(id.begin(), id.end(), [](char c) { return c > ' ' && c < 0x7f; });
    if (!printable) return invalidArgument("MQTT client id '" + shown(id) + "' must be printable ASCII without spaces");
    return Done{};
}

} // namespace fima::fleet
