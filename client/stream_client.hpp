// A client of the reader's binary stream (docs/protocol.md) for AMR controllers: connects, does the
// HELLO exchange, subscribes, and hands out RESULTs and HEARTBEATs one call at a time. Blocking,
// every wait bounded by a timeout; HEARTBEATs to the server are sent from receive() as the
// server's idle timeout needs them. Boost.Asio stays inside the .cpp.
//
//   fima::protocol::stream::StreamClient client;
//   if (auto e = client.connect("192.168.10.20", 5020)) return fail(e->message);
//   if (auto e = client.subscribe({.min_interval_ms = 0, .groups = kAllGroups})) return fail(e->message);
//   for (;;) {
//       auto event = client.receive();
//       if (auto* r = std::get_if<ResultMessage>(&event)) use(r->result);
//       else if (auto* e = std::get_if<ClientError>(&event)) return fail(e->message);
//   }
//
// Thread-safety: thread-bound (one thread uses a client at a time); distinct clients are independent.
#pragma once

#include <chrono>
#include <cstdint>
#include <memory>
#include <optional>
#include <string>
#include <variant>

#include "protocol/stream_messages.hpp"

namespace fima::protocol::stream {

struct StreamClientOptions {
    std::chrono::milliseconds connect_timeout{5000}; // name lookup, TCP connect and HELLO exchange
    std::chrono::milliseconds receive_timeout{5000}; // receive(): nothing from the server this long
    std::string name = "fima-stream-client";         // sent in HELLO (the server logs it)
    // RESULTs older than this on arrival (ResultTiming::arrival_age_ms: needs the timing group)
    // are not returned but counted in staleDropped(), and so are those whose age cannot be told
    // (no timing group, or an age the reader does not know); 0: every RESULT is returned.
    std::chrono::milliseconds max_age{0};
    // SO_RCVBUF: what this machine's kernel holds for the client while it is not reading (the
    // results that come first after a pause). 0: the system's default (128 KiB or more).
    int receive_buffer_bytes = 8192;
    // After an error, the next receive() connects and subscribes again (as the last connect() and
    // subscribe() did), first waiting reconnect_min, doubling with each failure to reconnect_max
    // (each wait +-20% at random, so that a fleet does not come back in step). The error itself
    // is still returned, once per loss: the caller learns that results stopped.
    bool reconnect = false;
    std::chrono::milliseconds reconnect_min{200};
    std::chrono::milliseconds reconnect_max{5000};
    // The newest protocol version asked for (docs/protocol.md §7): 2 names the cameras of a
    // reader of several; 1 behaves as a client from before them (camera 1's results).
    std::uint8_t max_version = kVersion;
};

enum class ClientFailure : std::uint8_t {
    Connect,  // name lookup or TCP connect failed (refused, unreachable)
    Timeout,  // the server sent nothing within the timeout
    Closed,   // the connection ended (by the server, or the network)
    Protocol, // the server sent something this client cannot accept (it was told with ERROR)
    Server,   // the server sent ERROR (`code` is its ErrorCode)
    Usage,    // a call out of order (receive before connect, ...)
};

struct ClientError {
    ClientFailure failure = ClientFailure::Closed;
    std::uint16_t code = 0; // Server: the server's ErrorCode; Protocol: the code this client sent
    std::string message;    // one line a person can act on
};

class StreamClient {
  public:
    explicit StreamClient(StreamClientOptions options = {});
    ~StreamClient();
    StreamClient(const StreamClient&) = delete;
    StreamClient& operator=(const StreamClient&) = delete;
    StreamClient(StreamClient&&) noexcept;
    StreamClient& operator=(StreamClient&&) noexcept;

    // Connects and exchanges HELLOs. Nothing on success.
    [[nodiscard]] std::optional<ClientError> connect(const std::string& host, std::uint16_t port);
    // Starts (or changes) the subscription. RESULTs follow. Subscribe::cameras chooses cameras in
    // a version 2 session (serverHello().cameras names them); in version 1 only camera 1 can be.
    [[nodiscard]] std::optional<ClientError> subscribe(const Subscribe& subscription);

    using Event = std::variant<ResultMessage, Heartbeat, ClientError>;
    // The next RESULT or HEARTBEAT (extension frames are skipped), or the error that closed the
    // connection. After an error the client is closed; connect() may be called again, or, with
    // `reconnect`, the next receive() does it (returning the reconnection's error while it fails).
    [[nodiscard]] Event receive();

    void close();
    [[nodiscard]] bool connected() const;
    [[nodiscard]] const Hello& serverHello() const; // valid after connect(); version 2: with the cameras
    [[nodiscard]] std::uint8_t version() const;     // the session's version, after connect()
    [[nodiscard]] std::uint64_t resultsReceived() const;
    [[nodiscard]] std::uint64_t droppedTotal() const; // sum of RESULT.dropped since connect()
    [[nodiscard]] std::uint64_t staleDropped() const; // RESULTs not returned for max_age since connect()
    [[nodiscard]] std::uint64_t reconnects() const;   // sessions opened again by receive() (reconnect)

  private:
    struct Impl;
    std::unique_ptr<Impl> impl_;
};

} // namespace fima::protocol::stream
