// libFuzzer target: arbitrary bytes as what a Modbus TCP client sends, cut into requests by
// mb::cutFrame (the framing the server uses: the MBAP length) and answered by ModbusServer::answer
// (the map's checks, the local FC08/FC43 replies, libmodbus's reply, the control writes), over a
// socketpair instead of a listener.
// Beyond the sanitizers' checks it aborts when
// - a request read is not answered with exactly one well-formed response: MBAP with the request's
//   transaction id, protocol 0, a length that matches, the same unit, and the request's function
//   code or that code | 0x80 with exception 1, 2 or 3; an FC08 answer that is not the request's
//   PDU echoed;
// - an exception is answered that the server did not count (an exception from libmodbus itself
//   means the map's checks let through a request libmodbus refuses), or a counted one is missing;
// - a register read of the control block gives the trigger register other than 0.
#include <modbus/modbus.h>

#include <algorithm>
#include <cerrno>
#include <cstddef>
#include <cstdint>
#include <cstdlib>
#include <fcntl.h>
#include <span>
#include <sys/socket.h>
#include <unistd.h>
#include <vector>

#include "protocol/modbus_map.hpp"
#include "server/net/modbus_server.hpp"

namespace mb = fima::protocol::modbus;

namespace {

void check(bool ok) {
    if (!ok) std::abort();
}

std::uint16_t be16(const std::uint8_t* p) { return static_cast<std::uint16_t>((p[0] << 8) | p[1]); }

struct Session {
    Session() {
        check(socketpair(AF_UNIX, SOCK_STREAM, 0, fds) == 0);
        ctx = modbus_new_tcp("127.0.0.1", 1502); // never connected: the socketpair is its socket
        check(ctx != nullptr);
        modbus_set_socket(ctx, fds[0]);
        check(fcntl(fds[1], F_SETFL, O_NONBLOCK) == 0);
    }
    ~Session() {
        modbus_free(ctx);
        close(fds[0]);
        close(fds[1]);
    }
    Session(const Session&) = delete;
    Session& operator=(const Session&) = delete;
    Session(Session&&) = delete;
    Session& operator=(Session&&) = delete;

    std::vector<std::uint8_t> responses() const {
        std::vector<std::uint8_t> out;
        std::uint8_t buf[4096];
        while (true) {
            const ssize_t n = read(fds[1], buf, sizeof buf);
            if (n <= 0) break;
            out.insert(out.end(), buf, buf + n);
        }
        return out;
    }

    int fds[2] = {-1, -1};
    modbus_t* ctx = nullptr;
};

// The one response to `request` at the start of `in`; consumes it. Returns whether it is an exception.
bool checkResponse(std::span<const std::uint8_t> request, std::span<const std::uint8_t>& in) {
    check(in.size() >= 9); // MBAP (7), function, at least one byte
    const std::size_t length = be16(&in[4]);
    check(length >= 3 && in.size() >= 6 + length);
    check(be16(&in[0]) == be16(&request[0])); // transaction id
    check(be16(&in[2]) == 0);                 // protocol
    check(in[6] == request[6]);               // unit
    const std::uint8_t function = request[7];
    const bool exception = in[7] == (function | 0x80U);
    check(exception || in[7] == function);
    if (exception) {
        check(length == 3);
        check(in[8] >= 1 && in[8] <= 3);
    } else if (function == 0x08) {
        check(length == be16(&request[4]) && std::equal(in.begin() + 7, in.begin() + 6 + length, request.begin() + 7));
    } else if (function == 0x03 || function == 0x04) {
        const std::uint16_t address = be16(&request[8]), count = be16(&request[10]);
        check(in[8] == 2 * count && length == 3U + in[8]);
        if (function == 0x03 && address <= mb::kTrigger && mb::kTrigger < address + count) {
            const std::size_t at = 9 + 2 * static_cast<std::size_t>(mb::kTrigger - address);
            check(be16(&in[at]) == 0); // the trigger register reads back 0
        }
    }
    in = in.subspan(6 + length);
    return exception;
}

} // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
    // Two cameras: unit ids 1 and 2 address their own blocks, any other the first's.
    static fima::server::ModbusServer server(
        [] {
            fima::server::ModbusOptions o;
            o.cameras = 2;
            return o;
        }(),
        {});
    static std::uint32_t sequence = 0;
    // A result now and then, so that acknowledge writes sometimes match.
    fima::protocol::ReaderResult result;
    result.sequence = ++sequence % 4;
    server.update(result, {});
    result.sequence = (sequence + 1) % 4;
    server.updateCamera(1, result, {});

    Session session;

    const auto before = server.stats();
    std::uint64_t answered = 0, exceptions = 0, not_modbus = 0;
    std::span<const std::uint8_t> rest(data, size);
    while (true) {
        const auto cut = mb::cutFrame(rest);
        if (cut.status != mb::Cut::Status::Frame) break; // the rest does not frame, or the input ended
        check(cut.size <= mb::kMaxAdu && cut.size >= mb::kMbapHeader + 1);
        const std::span<const std::uint8_t> request = rest.first(cut.size);
        rest = rest.subspan(cut.size);
        check(server.answer(session.ctx, request));
        const auto reply = session.responses();
        std::span<const std::uint8_t> in(reply);
        if (be16(&request[2]) != 0) { // not Modbus (the MBAP's protocol identifier): no answer
            ++not_modbus;
            check(in.empty());
            continue;
        }
        ++answered;
        if (checkResponse(request, in)) ++exceptions;
        check(in.empty()); // one response per request
    }
    const auto after = server.stats();
    check(after.requests - before.requests == answered);
    check(after.exceptions - before.exceptions == exceptions);
    check(after.not_modbus - before.not_modbus == not_modbus);
    return 0;
}
