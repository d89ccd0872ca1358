// The names an MQTT publisher is configured with, checked before any work: the broker's URL
// (mqtt://host[:port], mqtts://host[:port]), the client id, and the Sparkplug ids (group, edge node,
// device), which the specification forbids to contain the topic characters + / # (Sparkplug 3.0
// §4.1.1). The settings' rules (server/store/settings.cpp) and the publisher (fleet_publisher.hpp)
// use the same functions, so that a value the store takes is one the publisher can use.
// Thread-safety: pure functions; reentrant.
#pragma once

#include <string>
#include <string_view>

#include "core/common/expected.hpp"

namespace fima::fleet {

inline constexpr int kMqttPort = 1883;  // IANA's mqtt
inline constexpr int kMqttsPort = 8883; // IANA's secure-mqtt
inline constexpr std::size_t kMaxBrokerUrl = 255;
inline constexpr std::size_t kMaxSparkplugId = 64; // bytes, UTF-8
inline constexpr std::size_t kMaxClientId = 64;

struct BrokerUrl {
    bool tls = false;
    std::string host; // a DNS name, an IPv4 address, or an IPv6 address without its brackets
    int port = kMqttPort;
    // "host:port" ("[::1]:1883"): what status and the log show; never credentials.
    [[nodiscard]] std::string endpoint() const;
};

// `url` parsed: scheme mqtt or mqtts, a host (letters, digits, '-', '.', or [IPv6]), an optional
// port 1-65535 (default 1883, mqtts 8883), nothing else (no path, query, or user:password@: the
// credentials are settings of their own, mqtt.username and mqtt.password_file). Errors say what
// is wrong without echoing more than 64 characters of the input.
[[nodiscard]] Expected<BrokerUrl> parseBrokerUrl(std::string_view url);

// A Sparkplug group, edge node or device id as given in a setting: 1-64 bytes of printable
// UTF-8 (no control characters, no spaces), none of + / #. `what` names it in the error.
[[nodiscard]] Status checkSparkplugId(std::string_view id, std::string_view what);

// An id made from something else (the host name, a camera's name): the forbidden and control
// characters and spaces replaced by '_', cut to 64 bytes at a character boundary; "reader" when
// nothing is left. checkSparkplugId accepts what it returns.
[[nodiscard]] std::string sanitizeSparkplugId(std::string_view text);

// An MQTT client id: 1-64 printable ASCII characters without spaces (MQTT 3.1.1 §3.1.3.1 lets a
// broker refuse more; mosquitto takes them).
[[nodiscard]] Status checkClientId(std::string_view id);

} // namespace fima::fleet
