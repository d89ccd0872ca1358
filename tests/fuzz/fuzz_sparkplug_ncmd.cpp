// libFuzzer target: arbitrary bytes as an NCMD payload from the broker through
// fima::fleet::decodeNodeCommand (server/fleet/sparkplug.hpp), the one decoder of what the network
// sends the reader's MQTT publisher. Beyond the sanitizers' checks it aborts when
// - anything throws;
// - a payload larger than kMaxCommandBytes is accepted;
// - a refusal's message does not begin "NCMD refused" or is longer than 256 bytes;
// - Rebirth is found where the same bytes, parsed by the generated class, hold no metric
//   "Node Control/Rebirth" (or alias 1 without a name) that is boolean true;
// - decoding the same bytes twice gives different answers.
#include <cstddef>
#include <cstdint>
#include <cstdlib>
#include <string_view>

#include "server/fleet/sparkplug.hpp"
#include "sparkplug_b.pb.h"

namespace pb = org::eclipse::tahu::protobuf;
using fima::fleet::NodeCommand;

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
    const std::string_view bytes(reinterpret_cast<const char*>(data), size);
    try {
        const auto a = fima::fleet::decodeNodeCommand(bytes);
        const auto b = fima::fleet::decodeNodeCommand(bytes);
        if (a.ok() != b.ok() || (a.ok() && *a != *b)) std::abort();
        if (!a.ok()) {
            const std::string& m = a.error().message;
            if (m.rfind("NCMD refused", 0) != 0 || m.size() > 256) std::abort();
            return 0;
        }
        if (size > fima::fleet::kMaxCommandBytes) std::abort();
        if (*a == NodeCommand::Rebirth) {
            pb::Payload p;
            if (!p.ParseFromArray(data, static_cast<int>(size))) std::abort();
            bool found = false;
            for (const auto& m : p.metrics()) {
                const bool named = m.has_name() ? m.name() == fima::fleet::kRebirthMetric
                                                : m.has_alias() && m.alias() == fima::fleet::kRebirthAlias;
                found = found || (named && m.has_boolean_value() && m.boolean_value());
            }
            if (!found) std::abort();
        }
    } catch (...) { std::abort(); }
    return 0;
}
