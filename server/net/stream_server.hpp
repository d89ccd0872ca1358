// The binary stream listener (docs/protocol.md): AMR controllers connect over TCP, say HELLO,
// SUBSCRIBE, and receive a RESULT per reader result, HEARTBEATs when there is nothing to send.
//
// One session per connection, each on its own strand of the given io_context (which any number of
// threads may run), alive as long as an asynchronous operation holds it (shared_from_this). Each
// subscriber has its own bounded queue on the ResultBus: a slow client loses its own oldest
// results (counted, and told in the next RESULT's `dropped`), never slows the pipeline or another
// client. Every read has a deadline (HELLO within hello_timeout, then a frame at least every
// idle_timeout), every write too (write_timeout: a client that stops reading is closed). A frame
// that does not decode, or a message out of turn, is answered with ERROR and the connection
// closed; the server keeps serving.
//
// Admission (docs/protocol.md §5 "Admission"): a connection is *unidentified* until its HELLO
// decodes, *identified* after. Each open connection holds one of max_connections slots, until it
// closes or sends its last frame (ERROR). A
// connection that has not spoken never keeps a client out: when a new one arrives and every slot
// is taken, the server closes (ERROR TooManyConnections, counted in `evicted`) an unidentified
// one to make room: one that has sent no byte before one that has, from the address with the most
// unidentified connections, the oldest. Only when every slot holds an identified client is the
// newcomer refused (ERROR TooManyConnections, `refused`). Unidentified connections are kept to
// max_unidentified besides: beyond it a newcomer closes the oldest unidentified one that has sent
// nothing for eviction_grace (none such: the newcomer gets in, over the quota, while slots are
// free; a burst of clients connecting at once is not a flood). One address holds at most
// max_per_address connections (loopback exempt unless per_address_on_loopback): beyond it the
// newcomer closes that address's own unidentified one, or is refused (`refused_per_address`) when
// all of that address's are identified. An identified client is never closed to make room.
//
// Lifetimes: the server and the sessions share their state (shared_ptr), so the server may be
// destroyed before the last session ends. Call stop() before the io_context is destroyed, and do
// not destroy the io_context while the ResultBus may still publish to a session that was not
// stopped (the bus's notify hook posts to the session's strand).
// Threads and ownership: the acceptor and the admission decisions run on the server's own strand;
// each session on its own. The table of slots (who holds one, from which address, identified or
// not) is the server state's, under its mutex: the acceptor reads and evicts under it, a session
// marks itself identified and gives its slot back under it (before it closes its socket, so that
// a socket of the table is always open while the mutex is held); no session lock is taken under
// it, and no session is destroyed under it.
// Thread-safety: thread-safe (start, stop, stats and sessions may be called from any thread).
#pragma once

#include <chrono>
#include <cstdint>
#include <functional>
#include <memory>
#include <string>
#include <vector>

#include <boost/asio/io_context.hpp>
#include <boost/asio/ip/tcp.hpp>

#include "core/common/expected.hpp"
#include "protocol/reader_result.hpp"
#include "server/pipeline/result_bus.hpp"

namespace fima::server {

struct StreamServerOptions {
    std::size_t max_connections = 32;                   // slots: identified clients and unidentified connections
    std::size_t max_unidentified = 8;                   // connections without HELLO yet, before the oldest is closed
    std::size_t max_per_address = 8;                    // open connections from one IP address (0: no limit)
    bool per_address_on_loopback = false;               // max_per_address for 127.0.0.0/8 and ::1 too (tests)
    std::chrono::milliseconds eviction_grace{500};      // max_unidentified closes none younger that sent nothing
    std::size_t queue_capacity = 64;                    // results queued per subscriber before its oldest drop
    std::chrono::milliseconds hello_timeout{2000};      // from accept to the client's HELLO
    std::chrono::milliseconds idle_timeout{15000};      // longest silence from a client after HELLO
    std::chrono::milliseconds heartbeat_interval{1000}; // HEARTBEAT after this long without sending
    std::chrono::milliseconds write_timeout{10000};     // longest a frame may take to leave
    // At stop(), how long a subscriber's queued results may take to leave before ShuttingDown.
    std::chrono::milliseconds shutdown_drain{2000};
    std::string name = "fima-reader"; // sent in HELLO
    // The reader's cameras by name, camera 1 first (docs/protocol.md, version 2); empty: one, "camera1".
    std::vector<std::string> cameras;
    // Optional: camera k's counters, RESULT's counters group (thread-safe, quick).
    std::function<protocol::ReaderCounters(int camera)> counters;
    // Optional: camera k's state for HEARTBEAT and RESULT's timing group (protocol::stream::
    // ReaderState bits; thread-safe, quick). A subscriber whose results stop (a camera lost) has
    // it within heartbeat_interval.
    std::function<std::uint16_t(int camera)> reader_state;
    // Optional: whether the wall clock is synchronised (RESULT's timing group, HEARTBEAT; thread-safe, quick).
    std::function<protocol::ClockSync()> clock_sync;
    // SO_SNDBUF per connection (0: the system's, which Linux grows to megabytes for a reader that
    // reads slowly but steadily: its results would then arrive minutes late instead of being
    // dropped). 4 KiB asked (the kernel doubles it: 8 KiB) holds some 28 RESULTs of every group,
    // half a second at 60 Hz; a 60 Hz stream needs 17 KiB/s, so even a 100 ms round trip fills
    // only a fifth of it.
    int send_buffer_bytes = 4096;
    // A queued result older than this (from its capture) when its turn to be written comes is
    // dropped and counted in RESULT.dropped (0: never): a client that paused reads recent results
    // next, not the queue's backlog. Not applied while draining at stop().
    std::chrono::milliseconds max_result_age{1000};
};

struct StreamServerStats {
    std::uint64_t accepted = 0;            // connections accepted (refused ones included)
    std::uint64_t refused = 0;             // ERROR TooManyConnections at once: every slot, or its address's, identified
    std::uint64_t refused_per_address = 0; // of those, for max_per_address
    std::uint64_t evicted = 0;             // unidentified connections closed to make room for a newer one
    std::uint64_t protocol_errors = 0;     // sessions closed with an ERROR for what the client sent
    std::uint64_t timeouts = 0;            // sessions closed for silence or a stuck write
    std::uint64_t results_sent = 0;
    std::uint64_t results_dropped = 0; // lost in subscribers' queues
    std::size_t active = 0;            // connections holding a slot (open, not ending)
    std::size_t unidentified = 0;      // of those, without a HELLO yet
};

struct StreamSessionInfo {
    std::string peer;        // address:port
    std::string client_name; // from its HELLO
    bool subscribed = false;
    std::uint64_t results_sent = 0;
    std::uint64_t results_dropped = 0;
    std::uint64_t results_skipped = 0; // by the subscription's min_interval_ms
    std::uint32_t cameras = 0;         // the cameras it takes (bit k-1: camera k), once subscribed
};

namespace detail {
struct StreamServerState;
}

class StreamServer {
  public:
    StreamServer(boost::asio::io_context& io, ResultBus& bus, boost::asio::ip::tcp::endpoint endpoint,
                 StreamServerOptions options = {});
    ~StreamServer(); // stop()
    StreamServer(const StreamServer&) = delete;
    StreamServer& operator=(const StreamServer&) = delete;
    StreamServer(StreamServer&&) = delete;
    StreamServer& operator=(StreamServer&&) = delete;

    // Binds and listens (port 0: any free port, see localEndpoint()), then accepts on the
    // io_context. Errors: the address cannot be bound, or start was called twice.
    [[nodiscard]] Status start();
    // Stops accepting and ends every session: a subscriber is sent every result its queue holds
    // (within shutdown_drain; what is left then is dropped and counted), then ERROR ShuttingDown;
    // any other session gets ERROR ShuttingDown at once. Returns at once: the sessions end on the
    // io_context, which must run until sessionsAlive() is 0 (or the caller's deadline). Idempotent.
    void stop();
    // Sessions not finished yet (an ERROR on its way out, the linger after it): 0 once every
    // connection is closed.
    [[nodiscard]] std::size_t sessionsAlive() const;

    [[nodiscard]] boost::asio::ip::tcp::endpoint localEndpoint() const;
    [[nodiscard]] StreamServerStats stats() const;
    [[nodiscard]] std::vector<StreamSessionInfo> sessions() const;

  private:
    std::shared_ptr<detail::StreamServerState> state_;
};

} // namespace fima::server
