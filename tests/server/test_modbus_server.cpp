// The Modbus listener against a real Modbus client (libmodbus's own client side), on localhost.
#include <gtest/gtest.h>

#include <modbus/modbus.h>

#include <arpa/inet.h>
#include <atomic>
#include <cerrno>
#include <cmath>
#include <netinet/in.h>
#include <sys/socket.h>
#include <sys/time.h>
#include <system_error>
#include <thread>
#include <unistd.h>
#include <vector>

#include "server/net/modbus_server.hpp"
#include "tests/support/wait_for.hpp"

using namespace fima;
using namespace fima::server;
namespace mb = fima::protocol::modbus;
using namespace std::chrono_literals;

namespace {

struct Client {
    modbus_t* ctx = nullptr;
    explicit Client(int port) {
        ctx = modbus_new_tcp("127.0.0.1", port);
        modbus_set_response_timeout(ctx, 2, 0);
        if (modbus_connect(ctx) != 0) {
            modbus_free(ctx);
            ctx = nullptr;
        }
    }
    ~Client() {
        if (ctx != nullptr) {
            modbus_close(ctx);
            modbus_free(ctx);
        }
    }
    Client(const Client&) = delete;
    Client& operator=(const Client&) = delete;
    Client(Client&&) = delete;
    Client& operator=(Client&&) = delete;
};

protocol::ReaderResult result(std::uint32_t seq) {
    protocol::ReaderResult r;
    r.sequence = seq;
    r.capture_time_ms = 1797206400000ULL + seq;
    r.frame_number = seq * 2;
    r.pattern_seen = r.pose_valid = true;
    r.read_by = protocol::ReadBy::DataMatrix;
    r.payload = "DAH-pattern";
    r.id_top_right = 134;
    r.id_bottom_left = 479;
    r.submarker_mask = 0x0F;
    r.x_mm = static_cast<double>(seq) / 100; // lets a reader check one read is one result
    r.z_mm = 200;
    return r;
}

ModbusOptions ephemeral() {
    ModbusOptions o;
    o.port = 0;
    return o;
}

// A TCP connection to the server on localhost from `from` (any of 127.0.0.0/8 on Linux's
// loopback), every read bounded by 5 s; -1 when it cannot connect.
int connectFrom(int port, const char* from = "127.0.0.1") {
    const int s = socket(AF_INET, SOCK_STREAM, 0);
    const timeval tv{5, 0};
    setsockopt(s, SOL_SOCKET, SO_RCVTIMEO, &tv, sizeof tv);
    sockaddr_in local{};
    local.sin_family = AF_INET;
    inet_pton(AF_INET, from, &local.sin_addr);
    sockaddr_in a{};
    a.sin_family = AF_INET;
    a.sin_port = htons(static_cast<std::uint16_t>(port));
    a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
    if (bind(s, reinterpret_cast<sockaddr*>(&local), sizeof local) != 0 ||
        connect(s, reinterpret_cast<sockaddr*>(&a), sizeof a) != 0) {
        close(s);
        return -1;
    }
    return s;
}

// True once the server has closed the connection (the end of the stream or a reset); false when
// it is still open after the socket's 5 s read timeout.
bool closedByServer(int s) {
    std::uint8_t byte = 0;
    const ssize_t n = recv(s, &byte, 1, 0);
    return n == 0 || (n < 0 && errno != EAGAIN && errno != EWOULDBLOCK);
}

// A libmodbus client over a connection from `from`.
struct ClientFrom {
    modbus_t* ctx = nullptr;
    ClientFrom(int port, const char* from) : ctx(modbus_new_tcp("127.0.0.1", port)) {
        modbus_set_response_timeout(ctx, 2, 0);
        modbus_set_socket(ctx, connectFrom(port, from));
    }
    ~ClientFrom() {
        modbus_close(ctx);
        modbus_free(ctx);
    }
    ClientFrom(const ClientFrom&) = delete;
    ClientFrom& operator=(const ClientFrom&) = delete;
    ClientFrom(ClientFrom&&) = delete;
    ClientFrom& operator=(ClientFrom&&) = delete;
    bool reads() const {
        std::uint16_t v = 0;
        return modbus_read_input_registers(ctx, mb::kMapVersionReg, 1, &v) == 1 && v == mb::kMapVersion;
    }
};

using fima::testing::waitFor;

// Connections the listener has taken from the kernel so far.
std::uint64_t taken(const ModbusServer& server) {
    const auto st = server.stats();
    return st.connections + st.refused_connections;
}

} // namespace

TEST(ModbusServer, ServesTheLatestResultInBothTables) {
    ModbusServer server(ephemeral(), {});
    ASSERT_TRUE(server.start().ok());
    server.setFlags(true, false, true);
    server.update(result(41), {100, 3, 0, 59.9, 7.5, 9.5, 12});
    Client c(server.port());
    ASSERT_NE(c.ctx, nullptr);
    std::array<std::uint16_t, mb::kResultRegisters> in{}, hold{};
    ASSERT_EQ(modbus_read_input_registers(c.ctx, 0, mb::kResultRegisters, in.data()), mb::kResultRegisters);
    ASSERT_EQ(modbus_read_registers(c.ctx, 0, mb::kResultRegisters, hold.data()), mb::kResultRegisters);
    // The same registers, but for the two stamped at each read (the counter and the age, 92-95).
    for (std::size_t i = 0; i < mb::kResultRegisters; ++i) {
        if (i < mb::kReaderMs || i >= mb::kClockSync) { EXPECT_EQ(in[i], hold[i]) << "register " << i; }
    }
    const auto d = mb::decode(in);
    EXPECT_EQ(d.result.sequence, 41U);
    EXPECT_EQ(d.result.payload, "DAH-pattern");
    EXPECT_EQ(d.result.id_bottom_left, 479);
    EXPECT_DOUBLE_EQ(d.result.z_mm, 200);
    EXPECT_EQ(d.counters.reads, 100U);
    EXPECT_NE(d.status & mb::kReady, 0);
    EXPECT_NE(d.status & mb::kLightOn, 0);
    EXPECT_NE(d.status & mb::kResultAvailable, 0);
    server.stop();
}

// A camera lost or a replay finished (ready clear): the block keeps the last result's number but
// shows no reading, also for a result that arrives meanwhile; the finished bit and the skipped
// frames' count are served; ready again, the next result reads as it is.
TEST(ModbusServer, WhileNotReadyTheBlockShowsNoReading) {
    ModbusServer server(ephemeral(), {});
    ASSERT_TRUE(server.start().ok());
    server.setFlags(true, false, true);
    server.update(result(41), {100, 3, 0, 59.9, 7.5, 9.5, 12});
    Client c(server.port());
    ASSERT_NE(c.ctx, nullptr);
    std::array<std::uint16_t, mb::kResultRegisters> in{};
    const auto read = [&] {
        EXPECT_EQ(modbus_read_input_registers(c.ctx, 0, mb::kResultRegisters, in.data()), mb::kResultRegisters);
        return mb::decode(in);
    };
    auto d = read();
    EXPECT_NE(d.status & mb::kPoseValid, 0);
    EXPECT_NE(d.status & mb::kPatternSeen, 0);

    server.setFlags(false, false, true, true); // a replay's end
    d = read();
    EXPECT_EQ(d.status & (mb::kReady | mb::kPatternSeen | mb::kPoseValid | mb::kDockingValid | mb::kFault), 0);
    EXPECT_NE(d.status & mb::kFinished, 0);
    EXPECT_EQ(d.result.sequence, 41U); // the last result's number stays
    EXPECT_EQ(d.result.payload, "");
    EXPECT_EQ(d.result.id_bottom_left, -1);
    EXPECT_EQ(in[mb::kPoseZ + 1], 0);
    server.update(result(42), {101, 3, 0, 59.9, 7.5, 9.5, 12}); // a frame from before, still in flight
    d = read();
    EXPECT_EQ(d.result.sequence, 42U);
    EXPECT_EQ(d.status & mb::kPoseValid, 0);
    protocol::ReaderCounters counters{101, 3, 0, 0, 0, 0, 13, 5};
    server.updateCounters(counters);
    d = read();
    EXPECT_EQ(d.counters.skipped_frames, 5U);
    EXPECT_EQ(d.result.sequence, 42U);

    server.setFlags(true, false, true);
    EXPECT_EQ(read().status & mb::kPoseValid, 0); // nothing shown again from before
    server.update(result(43), counters);
    d = read();
    EXPECT_NE(d.status & mb::kPoseValid, 0);
    EXPECT_DOUBLE_EQ(d.result.z_mm, 200);
    EXPECT_EQ(d.status & mb::kFinished, 0);
    server.stop();
}

TEST(ModbusServer, RefusesWhatTheMapDoesNotHoldAndKeepsServing) {
    ModbusServer server(ephemeral(), {});
    ASSERT_TRUE(server.start().ok());
    Client c(server.port());
    ASSERT_NE(c.ctx, nullptr);
    std::array<std::uint16_t, 130> buf{};
    EXPECT_EQ(modbus_read_input_registers(c.ctx, 0, mb::kResultRegisters + 1, buf.data()), -1);
    EXPECT_EQ(errno, EMBXILADD);
    EXPECT_EQ(modbus_read_registers(c.ctx, mb::kResultRegisters, 4, buf.data()), -1); // 92-99: no register
    EXPECT_EQ(errno, EMBXILADD);
    EXPECT_EQ(modbus_write_register(c.ctx, mb::kPoseX, 5), -1); // results are read-only
    EXPECT_EQ(errno, EMBXILADD);
    EXPECT_EQ(modbus_write_register(c.ctx, mb::kLight, 2), -1);
    EXPECT_EQ(errno, EMBXILVAL);
    std::array<std::uint8_t, 4> bits{};
    EXPECT_EQ(modbus_read_bits(c.ctx, 0, 4, bits.data()), -1);
    EXPECT_EQ(errno, EMBXILADD);
    // Still serving, on the same connection.
    EXPECT_EQ(modbus_read_input_registers(c.ctx, 0, 2, buf.data()), 2);
    EXPECT_EQ(buf[1], mb::kMapVersion);
    EXPECT_EQ(server.stats().exceptions, 5U);
}

TEST(ModbusServer, ControlBlockWritesReachTheCallbacks) {
    std::atomic<int> light{-1};
    std::atomic<std::uint32_t> acked{0};
    ModbusCallbacks cb;
    cb.light = [&](std::size_t, bool on) { light = on ? 1 : 0; };
    cb.acknowledged = [&](std::size_t, std::uint32_t s) { acked = s; };
    ModbusServer server(ephemeral(), cb);
    ASSERT_TRUE(server.start().ok());
    server.update(result(0x10007), {});
    Client c(server.port());
    ASSERT_NE(c.ctx, nullptr);
    // The reserved registers (no triggered mode, no profiles in this version) refuse anything but
    // 0 with exception 03, so a PLC program that triggers learns that nothing happens; the
    // connection stays.
    EXPECT_EQ(modbus_write_register(c.ctx, mb::kTrigger, 1), -1);
    EXPECT_EQ(errno, EMBXILVAL);
    EXPECT_EQ(modbus_write_register(c.ctx, mb::kProfile, 7), -1);
    EXPECT_EQ(errno, EMBXILVAL);
    const std::array<std::uint16_t, 4> block_with_trigger = {1, 0, 1, 0};
    EXPECT_EQ(modbus_write_registers(c.ctx, mb::kControlStart, 4, block_with_trigger.data()), -1);
    EXPECT_EQ(light.load(), -1) << "a refused request changes nothing";
    EXPECT_EQ(modbus_write_register(c.ctx, mb::kTrigger, 0), 1);
    EXPECT_EQ(modbus_write_register(c.ctx, mb::kLight, 1), 1);
    const std::array<std::uint16_t, 2> two = {0, 0};
    EXPECT_EQ(modbus_write_registers(c.ctx, mb::kLight, 2, two.data()), 2);
    std::array<std::uint16_t, 4> ctl{};
    ASSERT_EQ(modbus_read_registers(c.ctx, mb::kControlStart, 4, ctl.data()), 4);
    EXPECT_EQ(ctl[0], 0);
    EXPECT_EQ(ctl[2], 0);
    EXPECT_EQ(ctl[3], 0);
    EXPECT_EQ(light.load(), 0);
    // Handshake: acknowledging the result's sequence (low word 0x0007) clears "result available";
    // a new result unacknowledged sets it again, and replacing that one sets "overrun".
    std::uint16_t status = 0;
    ASSERT_EQ(modbus_read_input_registers(c.ctx, mb::kStatus, 1, &status), 1);
    EXPECT_NE(status & mb::kResultAvailable, 0);
    EXPECT_EQ(modbus_write_register(c.ctx, mb::kAcknowledge, 0x0006), 1); // wrong one: no effect
    ASSERT_EQ(modbus_read_input_registers(c.ctx, mb::kStatus, 1, &status), 1);
    EXPECT_NE(status & mb::kResultAvailable, 0);
    EXPECT_EQ(modbus_write_register(c.ctx, mb::kAcknowledge, 0x0007), 1);
    ASSERT_EQ(modbus_read_input_registers(c.ctx, mb::kStatus, 1, &status), 1);
    EXPECT_EQ(status & mb::kResultAvailable, 0);
    EXPECT_EQ(acked.load(), 0x10007U);
    server.update(result(0x10008), {});
    server.update(result(0x10009), {});
    ASSERT_EQ(modbus_read_input_registers(c.ctx, mb::kStatus, 1, &status), 1);
    EXPECT_NE(status & mb::kResultAvailable, 0);
    EXPECT_NE(status & mb::kOverrun, 0);
}

TEST(ModbusServer, EightClientsAtOnceEachReadOneConsistentResult) {
    ModbusServer server(ephemeral(), {});
    ASSERT_TRUE(server.start().ok());
    server.setFlags(true, false, false); // ready: the results' poses are shown
    std::atomic<bool> run{true};
    std::thread updater([&] {
        for (std::uint32_t s = 1; run; ++s)
            server.update(result(s), {s, 0, 0, 60, 5, 7, 1});
    });
    std::atomic<int> reads{0}, inconsistent{0}, failures{0};
    std::vector<std::thread> clients;
    clients.reserve(8);
    for (int k = 0; k < 8; ++k) {
        clients.emplace_back([&] {
            Client c(server.port());
            if (c.ctx == nullptr) {
                ++failures;
                return;
            }
            std::array<std::uint16_t, mb::kResultRegisters> regs{};
            for (int i = 0; i < 100; ++i) {
                if (modbus_read_input_registers(c.ctx, 0, mb::kResultRegisters, regs.data()) != mb::kResultRegisters) {
                    ++failures;
                    continue;
                }
                const auto d = mb::decode(regs);
                // Every field of one read comes from the same result.
                if (d.result.frame_number != d.result.sequence * 2 || d.counters.reads != d.result.sequence ||
                    std::lround(d.result.x_mm * 100) != d.result.sequence % 2147483647) {
                    ++inconsistent;
                }
                ++reads;
            }
        });
    }
    for (auto& t : clients)
        t.join();
    run = false;
    updater.join();
    EXPECT_EQ(failures.load(), 0);
    EXPECT_EQ(inconsistent.load(), 0);
    EXPECT_EQ(reads.load(), 800);
    EXPECT_GE(server.stats().connections, 8U);
}

TEST(ModbusServer, HalfARequestOrAVanishingClientDoesNotStopIt) {
    ModbusOptions o = ephemeral();
    o.byte_timeout = 100ms;
    ModbusServer server(o, {});
    ASSERT_TRUE(server.start().ok());
    for (int k = 0; k < 3; ++k) {
        const int s = socket(AF_INET, SOCK_STREAM, 0);
        sockaddr_in a{};
        a.sin_family = AF_INET;
        a.sin_port = htons(static_cast<std::uint16_t>(server.port()));
        a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
        ASSERT_EQ(connect(s, reinterpret_cast<sockaddr*>(&a), sizeof a), 0);
        const std::uint8_t half[] = {0x00, 0x01, 0x00, 0x00, 0x00, 0x06, 0x01, 0x04}; // header, no body
        ASSERT_EQ(send(s, half, k == 2 ? 3 : sizeof half, 0), k == 2 ? 3 : static_cast<ssize_t>(sizeof half));
        if (k == 0) std::this_thread::sleep_for(300ms); // let the byte timeout pass
        close(s);
    }
    Client c(server.port());
    ASSERT_NE(c.ctx, nullptr);
    std::uint16_t v = 0;
    EXPECT_EQ(modbus_read_input_registers(c.ctx, mb::kMapVersionReg, 1, &v), 1);
    EXPECT_EQ(v, mb::kMapVersion);
}

// A client that sends requests and never reads the answers: once its socket is full the
// listener gives up on it after send_timeout, and the other clients are served meanwhile and after.
TEST(ModbusServer, AClientThatNeverReadsItsAnswersIsDroppedNotWaitedFor) {
    ModbusOptions o = ephemeral();
    o.send_timeout = 200ms;
    ModbusServer server(o, {});
    ASSERT_TRUE(server.start().ok());
    server.update(result(7), {});
    const int s = socket(AF_INET, SOCK_STREAM, 0);
    const int small = 4096;
    setsockopt(s, SOL_SOCKET, SO_RCVBUF, &small, sizeof small);
    const timeval tv{0, 200000}; // our own sends give up too, once the server stops reading
    setsockopt(s, SOL_SOCKET, SO_SNDTIMEO, &tv, sizeof tv);
    sockaddr_in a{};
    a.sin_family = AF_INET;
    a.sin_port = htons(static_cast<std::uint16_t>(server.port()));
    a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
    ASSERT_EQ(connect(s, reinterpret_cast<sockaddr*>(&a), sizeof a), 0);
    // FC04 of the whole result block: 12 bytes asked, 163 answered.
    std::vector<std::uint8_t> requests;
    for (int k = 0; k < 40000; ++k) { // 6.5 MB of answers: more than the kernel buffers on either side
        const std::uint8_t r[] = {static_cast<std::uint8_t>(k >> 8),
                                  static_cast<std::uint8_t>(k),
                                  0,
                                  0,
                                  0,
                                  6,
                                  1,
                                  4,
                                  0,
                                  0,
                                  0,
                                  static_cast<std::uint8_t>(mb::kResultRegisters)};
        requests.insert(requests.end(), std::begin(r), std::end(r));
    }
    std::size_t sent = 0;
    while (sent < requests.size()) { // until the server stops reading (it is stuck answering) or drops us
        const ssize_t n = send(s, requests.data() + sent, requests.size() - sent, MSG_NOSIGNAL);
        if (n <= 0) break; // the server stopped reading (blocked) or dropped us
        sent += static_cast<std::size_t>(n);
    }
    // The server gives up on it once an answer cannot leave for send_timeout (it holds about
    // 4 MB of answers first, on loopback): then it serves no one else's connection but ours.
    const auto until = std::chrono::steady_clock::now() + 60s;
    // (Accepted first: the kernel takes a connection and its bytes before the listener does.)
    while ((server.stats().connections == 0 || server.stats().clients > 0) && std::chrono::steady_clock::now() < until)
        std::this_thread::sleep_for(10ms);
    EXPECT_EQ(server.stats().clients, 0) << "the listener still holds (or is stuck on) the silent reader";
    // Other clients are served, within their own response timeout (2 s).
    for (int k = 0; k < 3; ++k) {
        Client c(server.port());
        ASSERT_NE(c.ctx, nullptr);
        std::uint16_t v = 0;
        EXPECT_EQ(modbus_read_input_registers(c.ctx, mb::kMapVersionReg, 1, &v), 1) << modbus_strerror(errno);
    }
    // The silent reader's connection was closed by the server: reading it ends.
    const timeval rtv{10, 0};
    setsockopt(s, SOL_SOCKET, SO_RCVTIMEO, &rtv, sizeof rtv);
    std::array<std::uint8_t, 65536> sink{};
    ssize_t n = 0;
    while ((n = recv(s, sink.data(), sink.size(), 0)) > 0) {}
    // The end of the stream, or a reset (our unread requests were still queued at the server).
    EXPECT_TRUE(n == 0 || errno == ECONNRESET)
        << "the connection is still open: " << std::error_code(errno, std::generic_category()).message()
        << " after sending " << sent << " bytes";
    close(s);
}

TEST(ModbusServer, ConnectionsBeyondTheLimitAreRefused) {
    ModbusOptions o = ephemeral();
    o.max_clients = 2;
    ModbusServer server(o, {});
    ASSERT_TRUE(server.start().ok());
    Client a(server.port()), b(server.port());
    std::uint16_t v = 0;
    ASSERT_EQ(modbus_read_input_registers(a.ctx, 1, 1, &v), 1);
    ASSERT_EQ(modbus_read_input_registers(b.ctx, 1, 1, &v), 1);
    Client c(server.port()); // accepted by the kernel, closed by the server
    if (c.ctx != nullptr) { EXPECT_EQ(modbus_read_input_registers(c.ctx, 1, 1, &v), -1); }
    EXPECT_EQ(server.stats().refused_connections, 1U);
    EXPECT_EQ(modbus_read_input_registers(a.ctx, 1, 1, &v), 1);
}

// Admission (issue 19): connections that never send a request do not keep a PLC out.

// The attack as found: a silent connection in every slot (all from one address, loopback's, which
// max_per_address leaves alone by default), then a PLC. The newcomer closes the oldest silent one.
TEST(ModbusServer, SilentConnectionsInEverySlotDoNotKeepAPlcOut) {
    ModbusOptions o = ephemeral();
    o.first_request_timeout = 60s; // the admission alone, not the deadline, makes room here
    ModbusServer server(o, {});
    ASSERT_TRUE(server.start().ok());
    ASSERT_EQ(o.max_clients, 16);
    std::vector<int> silent;
    silent.reserve(16);
    for (int k = 0; k < 16; ++k) {
        silent.push_back(connectFrom(server.port()));
        ASSERT_GE(silent.back(), 0);
    }
    ASSERT_TRUE(waitFor([&] { return server.stats().connections == 16; }));
    ClientFrom plc(server.port(), "127.0.0.1");
    EXPECT_TRUE(plc.reads()) << modbus_strerror(errno);
    EXPECT_TRUE(closedByServer(silent.front())) << "the oldest silent connection is still open";
    const auto st = server.stats();
    EXPECT_EQ(st.evicted, 1U);
    EXPECT_EQ(st.refused_connections, 0U);
    EXPECT_EQ(st.clients, 16);
    EXPECT_TRUE(plc.reads());
    for (const int s : silent)
        close(s);
}

TEST(ModbusServer, SilentConnectionsAreClosedAfterTheFirstRequestDeadline) {
    ModbusOptions o = ephemeral();
    o.first_request_timeout = 300ms;
    ModbusServer server(o, {});
    ASSERT_TRUE(server.start().ok());
    ClientFrom plc(server.port(), "127.0.0.1");
    ASSERT_TRUE(plc.reads());
    std::vector<int> silent;
    silent.reserve(4);
    for (int k = 0; k < 4; ++k)
        silent.push_back(connectFrom(server.port()));
    for (const int s : silent) {
        EXPECT_TRUE(closedByServer(s));
        close(s);
    }
    ASSERT_TRUE(waitFor([&] { return server.stats().first_request_timeouts == 4; }));
    std::this_thread::sleep_for(400ms); // the PLC, silent longer than the deadline, has spoken before: it stays
    EXPECT_TRUE(plc.reads()) << modbus_strerror(errno);
    const auto st = server.stats();
    EXPECT_EQ(st.idle_timeouts, 0U);
    EXPECT_EQ(st.evicted, 0U);
    EXPECT_EQ(st.clients, 1);
}

// Every slot held by a client that polls: a newcomer is refused, and none of them is closed for it.
TEST(ModbusServer, APlcThatPollsIsNeverClosedToMakeRoom) {
    ModbusOptions o = ephemeral();
    o.max_clients = 3;
    o.first_request_timeout = 60s;
    ModbusServer server(o, {});
    ASSERT_TRUE(server.start().ok());
    ClientFrom a(server.port(), "127.0.0.1"), b(server.port(), "127.0.0.1");
    ASSERT_TRUE(a.reads());
    ASSERT_TRUE(b.reads());
    std::vector<int> silent;
    silent.reserve(4);
    for (std::uint64_t k = 0; k < 4; ++k) { // each, in the last slot, closes the one before it
        silent.push_back(connectFrom(server.port()));
        ASSERT_TRUE(waitFor([&] { return taken(server) == 3 + k; }));
    }
    for (int k = 0; k < 3; ++k)
        EXPECT_TRUE(closedByServer(silent[k])) << k;
    ClientFrom c(server.port(), "127.0.0.1"); // takes the last silent one's slot
    EXPECT_TRUE(c.reads());
    EXPECT_TRUE(closedByServer(silent[3]));
    ClientFrom d(server.port(), "127.0.0.1");
    EXPECT_FALSE(d.reads());
    EXPECT_TRUE(a.reads());
    EXPECT_TRUE(b.reads());
    EXPECT_TRUE(c.reads());
    const auto st = server.stats();
    EXPECT_EQ(st.evicted, 4U);
    EXPECT_EQ(st.evicted_idle, 0U);
    EXPECT_EQ(st.refused_connections, 1U);
    for (const int s : silent)
        close(s);
}

// When every slot is held by clients that spoke, one silent for evict_idle_after makes room: the
// one silent longest.
TEST(ModbusServer, WhenFullTheClientSilentLongestPastEvictIdleAfterMakesRoom) {
    ModbusOptions o = ephemeral();
    o.max_clients = 2;
    o.evict_idle_after = 300ms;
    ModbusServer server(o, {});
    ASSERT_TRUE(server.start().ok());
    ClientFrom a(server.port(), "127.0.0.1"), b(server.port(), "127.0.0.1");
    ASSERT_TRUE(a.reads());
    ASSERT_TRUE(b.reads());
    std::this_thread::sleep_for(400ms);
    ASSERT_TRUE(b.reads()); // a is now the one silent longest
    ClientFrom c(server.port(), "127.0.0.1");
    EXPECT_TRUE(c.reads());
    EXPECT_FALSE(a.reads());
    EXPECT_TRUE(b.reads());
    EXPECT_EQ(server.stats().evicted_idle, 1U);
}

// max_per_address: one host (127.0.0.2, 127.0.0.3) holds that many connections at most; beyond it
// its newcomer closes its own silent connection, or is refused when all of its have spoken;
// another host (127.0.0.1) gets in.
TEST(ModbusServer, OneAddressCannotCrowdTheOthersOut) {
    ModbusOptions o = ephemeral();
    o.max_clients = 4;
    o.max_per_address = 2;
    o.per_address_on_loopback = true;
    o.first_request_timeout = 60s;
    ModbusServer server(o, {});
    ASSERT_TRUE(server.start().ok());
    ClientFrom first(server.port(), "127.0.0.2"), second(server.port(), "127.0.0.2");
    ASSERT_TRUE(first.reads());
    ASSERT_TRUE(second.reads());
    {
        ClientFrom third(server.port(), "127.0.0.2");
        EXPECT_FALSE(third.reads());
    }
    EXPECT_EQ(server.stats().refused_per_address, 1U);
    std::vector<int> silent;
    silent.reserve(3);
    for (std::uint64_t k = 0; k < 3; ++k) {
        silent.push_back(connectFrom(server.port(), "127.0.0.3"));
        ASSERT_TRUE(waitFor([&] { return taken(server) == 4 + k; }));
    }
    EXPECT_TRUE(closedByServer(silent[0]));
    EXPECT_EQ(server.stats().evicted, 1U);
    ClientFrom plc(server.port(), "127.0.0.1"); // every slot taken: a silent one goes
    EXPECT_TRUE(plc.reads()) << modbus_strerror(errno);
    EXPECT_TRUE(first.reads());
    EXPECT_TRUE(second.reads());
    const auto st = server.stats();
    EXPECT_EQ(st.evicted, 2U);
    EXPECT_EQ(st.refused_connections, 1U);
    EXPECT_EQ(st.refused_per_address, 1U);
    EXPECT_EQ(st.clients, 4);
    for (const int s : silent)
        close(s);
}

TEST(ModbusServer, BadBindingsAreClearErrors) {
    ModbusServer first(ephemeral(), {});
    ASSERT_TRUE(first.start().ok());
    ModbusOptions same;
    same.port = first.port();
    ModbusServer second(same, {});
    const auto s = second.start();
    ASSERT_FALSE(s.ok());
    EXPECT_NE(s.error().message.find("cannot listen"), std::string::npos) << s.error().message;
    ModbusOptions bad;
    bad.bind_address = "not-an-address";
    EXPECT_FALSE(ModbusServer(bad, {}).start().ok());
    bad = ModbusOptions{};
    bad.port = 70000;
    EXPECT_FALSE(ModbusServer(bad, {}).start().ok());
}

namespace {

// ModbusServer::answer over a socketpair, as the fuzzer drives it: the request's bytes in, the
// response's bytes out.
struct Pair {
    Pair() {
        EXPECT_EQ(socketpair(AF_UNIX, SOCK_STREAM, 0, fds), 0);
        ctx = modbus_new_tcp("127.0.0.1", 1502);
        modbus_set_socket(ctx, fds[0]);
    }
    ~Pair() {
        modbus_free(ctx);
        close(fds[0]);
        close(fds[1]);
    }
    Pair(const Pair&) = delete;
    Pair& operator=(const Pair&) = delete;
    Pair(Pair&&) = delete;
    Pair& operator=(Pair&&) = delete;

    std::vector<std::uint8_t> exchange(ModbusServer& server, const std::vector<std::uint8_t>& adu) const {
        server.answer(ctx, adu);
        std::vector<std::uint8_t> out(300);
        const ssize_t n = recv(fds[1], out.data(), out.size(), MSG_DONTWAIT);
        out.resize(n > 0 ? static_cast<std::size_t>(n) : 0);
        return out;
    }

    int fds[2] = {-1, -1};
    modbus_t* ctx = nullptr;
};

} // namespace

TEST(ModbusServer, AnswerTakesOneRequestWithoutAListener) {
    std::atomic<int> light{-1};
    ModbusCallbacks cb;
    cb.light = [&](std::size_t, bool on) { light = on ? 1 : 0; };
    ModbusServer server(ephemeral(), cb);
    Pair p;
    // Write single register 102 (light) = 1: echoed, and the callback told.
    const std::vector<std::uint8_t> write{0x00, 0x07, 0x00, 0x00, 0x00, 0x06, 0x01, 0x06, 0x00, 0x66, 0x00, 0x01};
    EXPECT_EQ(p.exchange(server, write), write);
    EXPECT_EQ(light.load(), 1);
    // Write multiple with a byte count that does not match its count: ILLEGAL DATA VALUE.
    const std::vector<std::uint8_t> mismatch{0x00, 0x08, 0x00, 0x00, 0x00, 0x09, 0x01, 0x10,
                                             0x00, 0x66, 0x00, 0x02, 0x02, 0x00, 0x01};
    EXPECT_EQ(p.exchange(server, mismatch),
              (std::vector<std::uint8_t>{0x00, 0x08, 0x00, 0x00, 0x00, 0x03, 0x01, 0x90, 0x03}));
    // A function code of 0x80 or more (an exception response's, never a request's): ILLEGAL
    // FUNCTION under the same code (libmodbus alone answered 0xC5 with 0x45, another function).
    EXPECT_EQ(p.exchange(server, {0x00, 0x0B, 0x00, 0x00, 0x00, 0x07, 0x01, 0xC5, 0x01, 0x00, 0x00, 0x00, 0x08}),
              (std::vector<std::uint8_t>{0x00, 0x0B, 0x00, 0x00, 0x00, 0x03, 0x01, 0xC5, 0x01}));
    // Shorter than a header and a function code: nothing to answer, nothing read past it.
    EXPECT_TRUE(p.exchange(server, {0x00, 0x09, 0x00, 0x00, 0x00, 0x01, 0x01}).empty());
    // A protocol identifier other than 0 is not Modbus: the light write is not done nor answered.
    EXPECT_TRUE(p.exchange(server, {0x00, 0x0C, 0x00, 0x40, 0x00, 0x06, 0x01, 0x06, 0x00, 0x66, 0x00, 0x00}).empty());
    EXPECT_EQ(light.load(), 1);
    EXPECT_EQ(server.stats().requests, 3U);
    EXPECT_EQ(server.stats().exceptions, 2U);
    EXPECT_EQ(server.stats().not_modbus, 1U);
}

TEST(ModbusServer, AnOversizedRequestClosesThatConnectionOnly) {
    ModbusServer server(ephemeral(), {});
    ASSERT_TRUE(server.start().ok());
    const int s = socket(AF_INET, SOCK_STREAM, 0);
    sockaddr_in a{};
    a.sin_family = AF_INET;
    a.sin_port = htons(static_cast<std::uint16_t>(server.port()));
    a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
    ASSERT_EQ(connect(s, reinterpret_cast<sockaddr*>(&a), sizeof a), 0);
    // A write of 147 registers with a byte count of 255: past the 260 bytes a Modbus TCP ADU may
    // have. There is no exception for a frame that cannot be one: the server closes the connection.
    std::vector<std::uint8_t> big{0x00, 0x01, 0x00, 0x00, 0x01, 0x2C, 0x01, 0x10, 0x00, 0x64, 0x00, 0x93, 0xFF};
    big.resize(6 + 300, 0);
    ASSERT_EQ(send(s, big.data(), big.size(), MSG_NOSIGNAL), static_cast<ssize_t>(big.size()));
    timeval tv{5, 0};
    setsockopt(s, SOL_SOCKET, SO_RCVTIMEO, &tv, sizeof tv);
    std::uint8_t byte = 0;
    EXPECT_LE(recv(s, &byte, 1, 0), 0); // closed (0) or reset (-1), never an answer
    close(s);
    Client c(server.port());
    ASSERT_NE(c.ctx, nullptr);
    std::uint16_t v = 0;
    EXPECT_EQ(modbus_read_input_registers(c.ctx, mb::kMapVersionReg, 1, &v), 1);
    EXPECT_EQ(v, mb::kMapVersion);
}

namespace {

// One reply read from `s` by its MBAP length (empty when none came within the socket's timeout).
std::vector<std::uint8_t> readReply(int s) {
    std::vector<std::uint8_t> out(6);
    auto readAll = [&](std::uint8_t* at, std::size_t n) {
        std::size_t got = 0;
        while (got < n) {
            const ssize_t k = recv(s, at + got, n - got, 0);
            if (k <= 0) return false;
            got += static_cast<std::size_t>(k);
        }
        return true;
    };
    if (!readAll(out.data(), 6)) return {};
    const std::size_t length = static_cast<std::size_t>((out[4] << 8) | out[5]);
    out.resize(6 + length);
    if (!readAll(out.data() + 6, length)) return {};
    return out;
}

std::vector<std::uint8_t> adu(std::uint16_t tid, const std::vector<std::uint8_t>& pdu) {
    std::vector<std::uint8_t> a{static_cast<std::uint8_t>(tid >> 8),
                                static_cast<std::uint8_t>(tid & 0xFF),
                                0,
                                0,
                                static_cast<std::uint8_t>((pdu.size() + 1) >> 8),
                                static_cast<std::uint8_t>((pdu.size() + 1) & 0xFF),
                                0x01};
    a.insert(a.end(), pdu.begin(), pdu.end());
    return a;
}

std::vector<std::uint8_t> exceptionReply(std::uint16_t tid, std::uint8_t function, std::uint8_t code) {
    return adu(tid, {static_cast<std::uint8_t>(function | 0x80), code});
}

} // namespace

// What PLC stacks send besides register reads (FC08 as a keep-alive, FC43 to identify the
// device), requests the map refuses, and one whose MBAP length counts a byte too many: each gets
// its answer, and the same connection goes on being served (libmodbus's own framing answered
// them, then misread the next request and closed the connection).
TEST(ModbusServer, EveryRequestIsAnsweredOnAConnectionThatStaysOpen) {
    ModbusOptions o = ephemeral();
    o.identity.revision = "9.8.7";
    ModbusServer server(o, {});
    ASSERT_TRUE(server.start().ok());
    server.setFlags(true, false, true);
    server.update(result(41), {});
    const int s = connectFrom(server.port());
    ASSERT_GE(s, 0);
    auto exchange = [&](const std::vector<std::uint8_t>& request) {
        EXPECT_EQ(send(s, request.data(), request.size(), MSG_NOSIGNAL), static_cast<ssize_t>(request.size()));
        return readReply(s);
    };
    const std::vector<std::uint8_t> read_version = adu(1, {0x04, 0x00, 0x01, 0x00, 0x01});
    const std::vector<std::uint8_t> version_reply = adu(1, {0x04, 0x02, 0x00, mb::kMapVersion});
    EXPECT_EQ(exchange(read_version), version_reply);
    // FC08 sub-function 0 (return query data): the request echoed.
    const auto echo = adu(2, {0x08, 0x00, 0x00, 0xA5, 0x37});
    EXPECT_EQ(exchange(echo), echo);
    // Other diagnostics sub-functions (serial-line counters, restart): ILLEGAL FUNCTION.
    EXPECT_EQ(exchange(adu(3, {0x08, 0x00, 0x01, 0x00, 0x00})), exceptionReply(3, 0x08, 0x01));
    // FC43/14 basic device identification, stream access from object 0.
    std::vector<std::uint8_t> ident{0x2B, 0x0E, 0x01, 0x81, 0x00, 0x00, 0x03};
    for (const auto& [id, text] : {std::pair{0, std::string("FiMa-Reader project")},
                                   {1, std::string("fima-reader")},
                                   {2, std::string("9.8.7")}}) {
        ident.push_back(static_cast<std::uint8_t>(id));
        ident.push_back(static_cast<std::uint8_t>(text.size()));
        ident.insert(ident.end(), text.begin(), text.end());
    }
    EXPECT_EQ(exchange(adu(4, {0x2B, 0x0E, 0x01, 0x00})), adu(4, ident));
    // ... individual access to object 2, and to one the device does not have.
    EXPECT_EQ(exchange(adu(5, {0x2B, 0x0E, 0x04, 0x02})),
              adu(5, {0x2B, 0x0E, 0x04, 0x81, 0x00, 0x00, 0x01, 0x02, 0x05, '9', '.', '8', '.', '7'}));
    EXPECT_EQ(exchange(adu(6, {0x2B, 0x0E, 0x04, 0x07})), exceptionReply(6, 0x2B, 0x02));
    // Another MEI type (CANopen, 13): ILLEGAL FUNCTION.
    EXPECT_EQ(exchange(adu(7, {0x2B, 0x0D, 0x00, 0x00})), exceptionReply(7, 0x2B, 0x01));
    // An FC04 read with one byte more than its PDU has (the MBAP length counts it): ILLEGAL DATA VALUE.
    EXPECT_EQ(exchange(adu(8, {0x04, 0x00, 0x01, 0x00, 0x01, 0x00})), exceptionReply(8, 0x04, 0x03));
    // A function the reader does not serve, with a body libmodbus has no length for.
    EXPECT_EQ(exchange(adu(9, {0x41, 0x00, 0x01, 0x02, 0x03})), exceptionReply(9, 0x41, 0x01));
    // Two requests in one segment: both answered, in order.
    auto two = adu(10, {0x08, 0x00, 0x00, 0x12, 0x34});
    const auto second = adu(11, {0x04, 0x00, 0x01, 0x00, 0x01});
    two.insert(two.end(), second.begin(), second.end());
    ASSERT_EQ(send(s, two.data(), two.size(), MSG_NOSIGNAL), static_cast<ssize_t>(two.size()));
    EXPECT_EQ(readReply(s), adu(10, {0x08, 0x00, 0x00, 0x12, 0x34}));
    EXPECT_EQ(readReply(s), adu(11, {0x04, 0x02, 0x00, mb::kMapVersion}));
    // And the connection still serves a plain read.
    EXPECT_EQ(exchange(read_version), version_reply);
    const auto st = server.stats();
    EXPECT_EQ(st.connections, 1U);
    EXPECT_EQ(st.malformed_frames, 0U);
    close(s);
}

// A client that trickles a request does not hold the listener: another client's polls are
// answered meanwhile, and the trickler is closed once byte_timeout has passed since its first byte.
TEST(ModbusServer, ATricklingClientDelaysNobodyAndIsClosed) {
    ModbusOptions o = ephemeral();
    o.byte_timeout = 300ms;
    ModbusServer server(o, {});
    ASSERT_TRUE(server.start().ok());
    const int slow = connectFrom(server.port());
    ASSERT_GE(slow, 0);
    const auto request = adu(1, {0x04, 0x00, 0x01, 0x00, 0x01});
    ASSERT_EQ(send(slow, request.data(), 3, MSG_NOSIGNAL), 3);
    Client c(server.port());
    ASSERT_NE(c.ctx, nullptr);
    std::uint16_t v = 0;
    EXPECT_EQ(modbus_read_input_registers(c.ctx, mb::kMapVersionReg, 1, &v), 1);
    EXPECT_TRUE(closedByServer(slow));
    EXPECT_EQ(server.stats().incomplete_requests, 1U);
    close(slow);
}

// An MBAP length that no Modbus TCP frame has (0, 1, or above 254): nothing says where the next
// frame starts, so that connection is closed, and counted.
TEST(ModbusServer, AnImpossibleMbapLengthClosesThatConnection) {
    ModbusServer server(ephemeral(), {});
    ASSERT_TRUE(server.start().ok());
    const int s = connectFrom(server.port());
    ASSERT_GE(s, 0);
    const std::uint8_t bad[] = {0x00, 0x01, 0x00, 0x00, 0x00, 0x01, 0x01};
    ASSERT_EQ(send(s, bad, sizeof bad, MSG_NOSIGNAL), static_cast<ssize_t>(sizeof bad));
    EXPECT_TRUE(closedByServer(s));
    close(s);
    EXPECT_TRUE(waitFor([&] { return server.stats().malformed_frames == 1; }));
}

// Register 102 reads the fill light as it is (status bit 7), not the last value a PLC wrote: a
// fresh start with the light on reads 1.
TEST(ModbusServer, TheLightRegisterReadsTheLight) {
    ModbusServer server(ephemeral(), {});
    ASSERT_TRUE(server.start().ok());
    server.setFlags(true, false, true);
    Client c(server.port());
    ASSERT_NE(c.ctx, nullptr);
    std::uint16_t light = 7, status = 0;
    ASSERT_EQ(modbus_read_registers(c.ctx, mb::kLight, 1, &light), 1);
    ASSERT_EQ(modbus_read_registers(c.ctx, mb::kStatus, 1, &status), 1);
    EXPECT_EQ(light, 1);
    EXPECT_NE(status & mb::kLightOn, 0);
    server.setFlags(true, false, false);
    ASSERT_EQ(modbus_read_registers(c.ctx, mb::kLight, 1, &light), 1);
    EXPECT_EQ(light, 0);
}

// Several cameras (docs/modbus.md "Several cameras"): unit id k reads and writes camera k's
// blocks; any other unit id camera 1's, as a reader of one camera answers every unit id.
TEST(ModbusServer, EachCameraHasItsBlocksAtItsUnitId) {
    std::vector<std::pair<std::size_t, bool>> lights;
    std::vector<std::pair<std::size_t, std::uint32_t>> acks;
    std::mutex mutex;
    ModbusCallbacks cb;
    cb.light = [&](std::size_t camera, bool on) {
        const std::lock_guard lock(mutex);
        lights.emplace_back(camera, on);
    };
    cb.acknowledged = [&](std::size_t camera, std::uint32_t s) {
        const std::lock_guard lock(mutex);
        acks.emplace_back(camera, s);
    };
    ModbusOptions o = ephemeral();
    o.cameras = 2;
    ModbusServer server(o, cb);
    ASSERT_TRUE(server.start().ok());
    server.setCameraFlags(0, true, false, true);
    server.setCameraFlags(1, false, true, false); // camera 2 lost: not ready, fault, light off
    auto second = result(900);
    second.payload = "BAY-2";
    server.updateCamera(0, result(41), {});
    server.updateCamera(1, second, {});
    server.updateCamera(7, result(1), {}); // no such camera: ignored
    Client c(server.port());
    ASSERT_NE(c.ctx, nullptr);
    const auto read = [&](int unit) {
        modbus_set_slave(c.ctx, unit);
        std::array<std::uint16_t, mb::kResultRegisters> in{};
        EXPECT_EQ(modbus_read_input_registers(c.ctx, 0, mb::kResultRegisters, in.data()), mb::kResultRegisters);
        return mb::decode(in);
    };
    EXPECT_EQ(read(1).result.sequence, 41U);
    EXPECT_EQ(read(1).result.payload, "DAH-pattern");
    const auto two = read(2);
    EXPECT_EQ(two.result.sequence, 900U);
    EXPECT_EQ(two.result.payload, "") << "not ready: no reading shown";
    EXPECT_NE(two.status & mb::kFault, 0);
    EXPECT_EQ(two.status & mb::kReady, 0);
    for (int other : {0, 3, 247, 255}) {
        const auto d = read(other);
        EXPECT_EQ(d.result.sequence, 41U) << "unit id " << other << " reads camera 1";
        EXPECT_EQ(d.status & mb::kFault, 0);
    }
    // Writes go to the addressed camera's control block only.
    modbus_set_slave(c.ctx, 2);
    EXPECT_EQ(modbus_write_register(c.ctx, mb::kLight, 1), 1);
    EXPECT_EQ(modbus_write_register(c.ctx, mb::kAcknowledge, 900 & 0xFFFF), 1);
    std::uint16_t light_reg = 0;
    ASSERT_EQ(modbus_read_registers(c.ctx, mb::kLight, 1, &light_reg), 1);
    EXPECT_EQ(light_reg, 1);
    modbus_set_slave(c.ctx, 1);
    ASSERT_EQ(modbus_read_registers(c.ctx, mb::kLight, 1, &light_reg), 1);
    EXPECT_EQ(light_reg, 1) << "camera 1's light is as its flags say (on)";
    std::uint16_t status = 0;
    ASSERT_EQ(modbus_read_input_registers(c.ctx, mb::kStatus, 1, &status), 1);
    EXPECT_NE(status & mb::kResultAvailable, 0) << "camera 2's acknowledgement is not camera 1's";
    {
        const std::lock_guard lock(mutex);
        ASSERT_EQ(lights.size(), 1U);
        EXPECT_EQ(lights[0], std::make_pair(std::size_t{1}, true));
        ASSERT_EQ(acks.size(), 1U);
        EXPECT_EQ(acks[0], std::make_pair(std::size_t{1}, std::uint32_t{900}));
    }
    server.stop();

    ModbusOptions bad = ephemeral();
    bad.cameras = 0;
    ModbusServer none(bad, {});
    EXPECT_FALSE(none.start().ok());
}
