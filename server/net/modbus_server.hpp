// The Modbus TCP listener (docs/modbus.md): serves the latest reader result from the register
// map of protocol/modbus_map.hpp to PLCs, and takes the control block's writes.
//
// The listener has its own thread: one poll() loop over the listening socket and every client
// (max_clients at once, by default 16). It reads without blocking and frames requests itself by
// the MBAP length (mb::cutFrame; libmodbus's modbus_receive frames by function code, so a request
// it does not know, or one byte too long, left the next request misaligned and the connection was
// closed after one answer). Each request is checked against the map (anything outside it: ILLEGAL
// DATA ADDRESS, bad values or sizes: ILLEGAL DATA VALUE, unknown functions: ILLEGAL FUNCTION);
// FC08/0 and FC43/14 are answered here (mb::localReply), the register functions by libmodbus's
// modbus_reply, from registers copied whole from the latest image under a lock, so one read of
// the result block is always one result. A refused request leaves the connection open.
// Clients that stay silent longer than idle_timeout, or stop in the middle of a request for
// byte_timeout, are disconnected.
//
// Admission (docs/modbus.md "Connection"): a connection that has sent no whole Modbus request yet
// is closed after first_request_timeout, and never keeps a PLC out: when every slot is taken, a
// newcomer closes (counted in `evicted`) one that has sent nothing, one with no bytes waiting
// before one with, from the address with the most such connections, the oldest; failing that,
// the client silent the longest if it has been silent evict_idle_after (`evicted_idle`); failing
// that (every slot held by a client that polls), the newcomer is closed at once
// (`refused_connections`). One address holds at most max_per_address connections (loopback exempt
// unless per_address_on_loopback): beyond it the newcomer closes one of that address's by the same
// rules, or is refused (`refused_per_address`). A PLC that polls keeps its connection.
//
// Threads: start() spawns the Modbus thread, stop() (or the destructor) joins it; the thread alone
// owns the listening socket, the clients' sockets and their table (who spoke, when, from where).
// update() and setFlags() may be called from any thread. The callbacks run on the Modbus thread and
// must not block (post the work elsewhere). The image, the control block and the stats are under
// the mutex.
// Thread-safety: thread-safe.
#pragma once

#include <atomic>
#include <chrono>
#include <cstdint>
#include <functional>
#include <mutex>
#include <span>
#include <string>
#include <thread>
#include <vector>

#include "core/common/expected.hpp"
#include "protocol/modbus_map.hpp"

// libmodbus's types, kept out of this header.
using modbus_t = struct _modbus;                   // NOLINT(bugprone-reserved-identifier)
using modbus_mapping_t = struct _modbus_mapping_t; // NOLINT(bugprone-reserved-identifier)

namespace fima::server {

struct ModbusOptions {
    std::string bind_address = "127.0.0.1";
    int port = 1502;                                       // 0: any free port (see ModbusServer::port())
    int max_clients = 16;                                  // clients that spoke and connections that have not yet
    int max_per_address = 8;                               // open connections from one IPv4 address (0: no limit)
    bool per_address_on_loopback = false;                  // max_per_address for 127.0.0.0/8 too (tests)
    std::chrono::milliseconds first_request_timeout{5000}; // from accept to the first whole request
    std::chrono::milliseconds idle_timeout{60000};         // longest silence after a request
    std::chrono::milliseconds evict_idle_after{10000};     // when full, a client this silent makes room (0: never)
    std::chrono::milliseconds byte_timeout{200};           // the rest of a request, once it started
    // The longest an answer may take to leave (SO_SNDTIMEO): a client that sends requests and
    // never reads the answers fills its socket, and is then disconnected instead of blocking the
    // listener thread (and every other client) for ever.
    std::chrono::milliseconds send_timeout{1000};
    protocol::modbus::DeviceIdentity identity; // FC43/14's answer (the service sets the revision)
    // Cameras served (1..255, docs/modbus.md "Several cameras"): a request's unit id k in 1..cameras
    // reads and writes camera k's result and control blocks; any other unit id (0, 255, a PLC's
    // default) camera 1's, as a reader of one camera answers every unit id.
    int cameras = 1;
};

// `camera`: 0-based (unit id k is camera k - 1).
struct ModbusCallbacks {
    std::function<void(std::size_t camera, bool on)> light;              // register 102
    std::function<void(std::size_t camera, std::uint32_t)> acknowledged; // register 101 matched the result sequence
    std::function<protocol::ClockSync()> clock_sync; // register 96 (quick, any thread); none: unknown
};

struct ModbusStats {
    std::uint64_t requests = 0;
    std::uint64_t exceptions = 0;             // requests answered with a Modbus exception
    std::uint64_t writes = 0;                 // control-block writes accepted
    std::uint64_t not_modbus = 0;             // frames with a protocol identifier other than 0: not answered
    std::uint64_t connections = 0;            // admitted
    std::uint64_t refused_connections = 0;    // closed at once: every slot (or its address's) held by active clients
    std::uint64_t refused_per_address = 0;    // of those, for max_per_address
    std::uint64_t evicted = 0;                // closed before a first request, to make room for a newer connection
    std::uint64_t evicted_idle = 0;           // closed after evict_idle_after of silence, to make room
    std::uint64_t first_request_timeouts = 0; // closed for no request within first_request_timeout
    std::uint64_t idle_timeouts = 0;          // closed for silence after a request (idle_timeout)
    std::uint64_t incomplete_requests = 0;    // closed in the middle of a request for byte_timeout
    std::uint64_t malformed_frames = 0;       // closed for an MBAP length outside 2-254 (no framing after it)
    int clients = 0;
    int unidentified = 0; // of those, without a request yet
};

class ModbusServer {
  public:
    ModbusServer(ModbusOptions options, ModbusCallbacks callbacks);
    ~ModbusServer();
    ModbusServer(const ModbusServer&) = delete;
    ModbusServer& operator=(const ModbusServer&) = delete;
    ModbusServer(ModbusServer&&) = delete;
    ModbusServer& operator=(ModbusServer&&) = delete;

    // Binds and starts serving. Errors: the address cannot be bound (in use, no permission for
    // a port below 1024, bad address), with the reason.
    [[nodiscard]] Status start();
    void stop();
    [[nodiscard]] int port() const { return bound_port_.load(); }

    // A new result of `camera` (0-based; update() is camera 1's): its image replaces the
    // previous one whole. A camera out of range is ignored, in these three.
    void updateCamera(std::size_t camera, const protocol::ReaderResult& result,
                      const protocol::ReaderCounters& counters);
    void update(const protocol::ReaderResult& result, const protocol::ReaderCounters& counters) {
        updateCamera(0, result, counters);
    }
    // Server state bits (ready, fault, light on, finished, image degraded); result-available and
    // overrun are kept by the server itself from update() and the acknowledge register. While
    // ready is clear (a camera lost, a replay finished) the block shows no reading: the latest
    // result keeps its sequence, capture time and frame number, but says no pattern (no pose,
    // docking, ids or payload), and so does a result that arrives meanwhile (from frames before
    // the loss): a pose is never shown valid from a camera that no longer delivers.
    void setCameraFlags(std::size_t camera, bool ready, bool fault, bool light_on, bool finished = false,
                        bool image_degraded = false);
    void setFlags(bool ready, bool fault, bool light_on, bool finished = false, bool image_degraded = false) {
        setCameraFlags(0, ready, fault, light_on, finished, image_degraded);
    }
    // The counters alone (the skipped-frame count moves without results), the result kept.
    void updateCameraCounters(std::size_t camera, const protocol::ReaderCounters& counters);
    void updateCounters(const protocol::ReaderCounters& counters) { updateCameraCounters(0, counters); }

    [[nodiscard]] ModbusStats stats() const;

    // Answers one request ADU as mb::cutFrame cuts it (MBAP header and PDU) on ctx's socket,
    // as the Modbus thread answers each: checked against the map first (breaking it: an exception
    // reply), else libmodbus's reply from the latest image, then its control writes applied.
    // The Modbus thread is its only caller in the service; the unit tests and the fuzzer
    // (tests/fuzz/fuzz_modbus_request.cpp) call it over a socketpair, with the server not started.
    // False when the answer could not be sent (the Modbus thread then drops the client).
    bool answer(modbus_t* ctx, std::span<const std::uint8_t> adu);

  private:
    static constexpr int kPollMs = 50; // how late byte_timeout and the other deadlines may be noticed
    void run(int listen_socket, modbus_t* ctx);
    // Reads what client `fd` sent into `pending` and answers every whole request in it (framed by
    // the MBAP length, mb::cutFrame). False: the client closed, or sent a frame that cannot be
    // Modbus TCP, or its answer could not be sent; the caller drops it.
    bool receive(modbus_t* ctx, int fd, std::vector<std::uint8_t>& pending,
                 std::chrono::steady_clock::time_point& partial_since, bool& spoke,
                 std::chrono::steady_clock::time_point now);
    // One camera's blocks: its latest result, its image and its control block.
    struct Unit {
        protocol::ReaderResult result;
        protocol::ReaderCounters counters;
        protocol::modbus::ServerFlags flags;
        protocol::modbus::ResultImage image{};
        protocol::modbus::ControlImage control{};
        bool handshake_used = false; // the PLC acknowledged a result once
        void refresh();              // re-encodes image from the stored result; mutex_ held
    };
    // The camera a request's unit id addresses (0-based).
    [[nodiscard]] std::size_t cameraOf(std::uint8_t unit_id) const;

    ModbusOptions options_;
    ModbusCallbacks callbacks_;
    mutable std::mutex mutex_;
    std::vector<Unit> units_; // one per camera, fixed at construction
    ModbusStats stats_;
    std::atomic<bool> stopping_{false};
    std::atomic<int> bound_port_{0};
    int wake_pipe_[2] = {-1, -1};     // stop() writes to it to wake select()
    modbus_mapping_t* map_ = nullptr; // libmodbus's register tables; answer()'s caller's alone
    std::thread thread_;
};

} // namespace fima::server
