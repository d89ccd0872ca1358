#include "server/net/stream_server.hpp"

#include <algorithm>
#include <array>
#include <atomic>
#include <bit>
#include <deque>
#include <limits>
#include <map>
#include <mutex>
#include <utility>

#include <boost/asio.hpp>

#include <linux/sockios.h>
#include <sys/ioctl.h>

#include "protocol/stream_frame.hpp"
#include "protocol/stream_messages.hpp"
#include "server/net/reader_result_from_frame.hpp"

namespace fima::server {

namespace asio = boost::asio;
using tcp = asio::ip::tcp;
using Clock = std::chrono::steady_clock;
namespace ps = protocol::stream;

namespace detail {

class StreamSession;

// One slot of max_connections: a connection that was admitted and has not closed yet.
struct Slot {
    std::weak_ptr<StreamSession> session;
    asio::ip::address address; // the peer's, IPv4-mapped IPv6 as IPv4
    int fd = -1;               // the session's socket: open while the slot is in the table
    Clock::time_point since;   // accepted
    bool identified = false;   // its HELLO decoded
    bool heard = false;        // it sent a byte (the session read one)
};

enum class Admission : std::uint8_t { Admit, RefuseFull, RefuseAddress };

struct StreamServerState : std::enable_shared_from_this<StreamServerState> {
    StreamServerState(asio::io_context& io_context, ResultBus& result_bus, tcp::endpoint where, StreamServerOptions o)
        : io(io_context), bus(result_bus), endpoint(std::move(where)), options(std::move(o)),
          strand(asio::make_strand(io_context)), acceptor(strand), retry_timer(strand) {}

    void accept();
    void onAccept(const boost::system::error_code& ec, tcp::socket socket);
    void stopOnStrand();

    // The slot table (mutex held unless said otherwise).
    Admission admit(const asio::ip::address& address, std::vector<std::shared_ptr<StreamSession>>& evicted_sessions);
    std::map<std::uint64_t, Slot>::iterator victim(const asio::ip::address* only, bool quota);
    void evict(std::map<std::uint64_t, Slot>::iterator it, std::vector<std::shared_ptr<StreamSession>>& out);
    bool capsAddress(const asio::ip::address& address) const;
    // From a session's strand (they lock the mutex): false when the slot was taken back (evicted).
    bool identify(std::uint64_t slot);
    void heard(std::uint64_t slot);
    void release(std::uint64_t slot);

    asio::io_context& io;
    ResultBus& bus;
    tcp::endpoint endpoint;
    const StreamServerOptions options;
    asio::strand<asio::io_context::executor_type> strand; // the acceptor's
    tcp::acceptor acceptor;
    asio::steady_timer retry_timer;
    std::atomic<bool> stopped{false};

    mutable std::mutex mutex;            // guards the fields below
    std::map<std::uint64_t, Slot> slots; // by slot number: the order of admission, oldest first
    std::uint64_t next_slot = 1;         // 0: none
    std::size_t unidentified = 0;        // slots not identified
    tcp::endpoint local;
    bool started = false;

    std::atomic<std::uint64_t> accepted{0}, refused{0}, refused_per_address{0}, evicted{0};
    std::atomic<std::uint64_t> protocol_errors{0}, timeouts{0};
    std::atomic<std::uint64_t> results_sent{0}, results_dropped{0};
    std::atomic<std::size_t> sessions{0}; // StreamSession objects alive (their sockets may still be open)
};

// The bus's notify hook for one session: posts one wake-up at a time to the session's strand,
// and never after the session closed it (so the bus never posts to a finished session).
struct NotifyGate {
    std::mutex mutex;
    bool open = true;
    std::atomic<bool> pending{false};
    std::weak_ptr<StreamSession> session;
    asio::any_io_executor executor;
};

class StreamSession : public std::enable_shared_from_this<StreamSession> {
  public:
    StreamSession(tcp::socket socket, std::shared_ptr<StreamServerState> state, const tcp::endpoint& peer)
        : socket_(std::move(socket)), state_(std::move(state)), read_deadline_(socket_.get_executor()),
          write_deadline_(socket_.get_executor()), heartbeat_timer_(socket_.get_executor()),
          peer_(peer.address().to_string() + ":" + std::to_string(peer.port())) {
        ++state_->sessions;
    }
    ~StreamSession() {
        giveBackSlot();
        closeGate();
        --state_->sessions;
    }
    StreamSession(const StreamSession&) = delete;
    StreamSession& operator=(const StreamSession&) = delete;
    StreamSession(StreamSession&&) = delete;
    StreamSession& operator=(StreamSession&&) = delete;

    // On the acceptor's strand, before start(): the slot it holds, or the ERROR it is refused with.
    void admitted(std::uint64_t slot) { slot_ = slot; }
    void refuse(std::string why) { refusal_ = std::move(why); }
    [[nodiscard]] int nativeHandle() { return socket_.native_handle(); }

    // Called on the acceptor's strand: everything the session does happens on its own.
    void start() {
        asio::dispatch(socket_.get_executor(), [self = shared_from_this()] { self->run(); });
    }

  private:
    void run() {
        boost::system::error_code ec;
        socket_.set_option(tcp::no_delay(true), ec);
        if (state_->options.send_buffer_bytes > 0)
            socket_.set_option(asio::socket_base::send_buffer_size(state_->options.send_buffer_bytes), ec);
        // Expiries first: a timer's default expiry has passed already.
        const bool refused = slot_ == 0;
        read_deadline_.expires_at(refused ? Clock::time_point::max() : Clock::now() + state_->options.hello_timeout);
        write_deadline_.expires_at(Clock::time_point::max());
        watch(read_deadline_, &StreamSession::onReadDeadline);
        watch(write_deadline_, &StreamSession::onWriteDeadline);
        if (refused) {
            sendErrorAndClose(ps::ErrorCode::TooManyConnections, refusal_, false);
            return;
        }
        doRead();
    }

  public:
    // From any thread: the server is stopping. A subscriber first gets every result its queue
    // holds (shutdown_drain bounds it), then ERROR ShuttingDown; any other session that at once.
    void shutdown() {
        asio::post(socket_.get_executor(), [self = shared_from_this()] { self->drainThenClose(); });
    }

    // From the acceptor's strand, its slot already taken back: a newer connection needs it.
    void evict() {
        asio::post(socket_.get_executor(), [self = shared_from_this()] { self->evicted(); });
    }

    void onQueued() {
        if (auto g = gate_) g->pending.store(false);
        doWrite();
    }

    [[nodiscard]] StreamSessionInfo info() const {
        StreamSessionInfo i;
        {
            const std::lock_guard lock(info_mutex_);
            i.client_name = client_name_;
            if (info_subscription_) i.results_dropped = info_subscription_->dropped();
            i.cameras = info_cameras_;
        }
        i.peer = peer_;
        i.subscribed = subscribed_.load();
        i.results_sent = sent_.load();
        i.results_skipped = skipped_.load();
        return i;
    }

  private:
    // Draining: the server stops; the queued results go out, then ERROR ShuttingDown.
    enum class Phase : std::uint8_t { AwaitHello, Ready, Streaming, Draining, Closing, Closed };

    using TimerHandler = void (StreamSession::*)();
    void watch(asio::steady_timer& timer, TimerHandler handler) {
        timer.async_wait(
            [self = shared_from_this(), handler](const boost::system::error_code&) { ((*self).*handler)(); });
    }

    // The deadline pattern: the wait ends whenever the expiry changes; only a past expiry counts.
    void onReadDeadline() {
        if (phase_ == Phase::Closed) return;
        if (read_deadline_.expiry() <= Clock::now()) {
            if (phase_ == Phase::Closing) return close(); // the linger after ERROR is over
            ++state_->timeouts;
            const bool hello = phase_ == Phase::AwaitHello;
            const auto ms = (hello ? state_->options.hello_timeout : state_->options.idle_timeout).count();
            sendErrorAndClose(ps::ErrorCode::Timeout,
                              (hello ? "no HELLO within " : "nothing received for ") + std::to_string(ms) + " ms",
                              false);
        }
        watch(read_deadline_, &StreamSession::onReadDeadline);
    }

    // Bytes in the socket's send queue that the client has not acknowledged yet (-1: unknown).
    int unacknowledged() {
        int n = 0;
        return ::ioctl(socket_.native_handle(), SIOCOUTQ, &n) == 0 ? n : -1;
    }

    void onWriteDeadline() {
        if (phase_ == Phase::Closed) return;
        if (write_deadline_.expiry() <= Clock::now()) {
            // A client that reads slowly empties the send queue slowly, and the kernel takes a new
            // frame only once a third of it has left: that may take longer than write_timeout.
            // It still reads (its queue shrank): give it another write_timeout.
            const int queued = unacknowledged();
            if (queued >= 0 && queued < queued_at_write_) {
                queued_at_write_ = queued;
                write_deadline_.expires_after(state_->options.write_timeout);
                watch(write_deadline_, &StreamSession::onWriteDeadline);
                return;
            }
            ++state_->timeouts; // the client stopped reading: nothing more can reach it
            close();
            return;
        }
        watch(write_deadline_, &StreamSession::onWriteDeadline);
    }

    // A HEARTBEAT goes out once heartbeat_ has passed since the last frame left (any frame: a
    // RESULT counts), so the longest silence a client sees is heartbeat_ plus the timer's latency.
    void onHeartbeatTimer(const boost::system::error_code& ec) {
        if (ec || phase_ >= Phase::Draining) return;
        if (!writing_ && control_.empty() && Clock::now() - last_sent_ >= heartbeat_) {
            const std::uint64_t lost = subscription_ ? subscription_->dropped() + aged_ : 0;
            ps::Heartbeat h{wallMs(), lost};
            h.reader_state = readerState(1);
            h.clock = clockSync();
            h.sent_mono_ms = protocol::monotonicMs();
            if (version_ >= 2) { // each camera's state
                for (int k = 1; k <= cameraCount(); ++k)
                    h.camera_states.push_back(readerState(k));
            }
            control_.push_back(encoder_.encode(ps::MessageType::Heartbeat, ps::encodePayload(h), version_));
            doWrite();
        }
        armHeartbeat();
    }

    // The timer is set for heartbeat_ after the last frame left; while a frame is being written
    // (last_sent_ moves when it has), a whole period from now.
    void armHeartbeat() {
        if (heartbeat_.count() <= 0) return;
        const auto now = Clock::now();
        const auto due = last_sent_ + heartbeat_;
        heartbeat_timer_.expires_at(writing_ || !control_.empty() || due <= now ? now + heartbeat_ : due);
        heartbeat_timer_.async_wait(
            [self = shared_from_this()](const boost::system::error_code& ec) { self->onHeartbeatTimer(ec); });
    }

    // The server's heartbeat period for a client whose HELLO says it closes a connection silent
    // for `client_idle_ms` (0: never): often enough for it (a third of it, as a client is asked to
    // do for the server's), never more often than kMinHeartbeat. A server set to send none (0)
    // sends none.
    [[nodiscard]] std::chrono::milliseconds heartbeatFor(std::uint32_t client_idle_ms) const {
        const auto ours = state_->options.heartbeat_interval;
        if (client_idle_ms == 0 || ours.count() <= 0) return ours;
        return std::min(ours, std::max(std::chrono::milliseconds(client_idle_ms / 3), kMinHeartbeat));
    }

    void doRead() {
        reading_ = true;
        socket_.async_read_some(
            asio::buffer(read_buffer_),
            [self = shared_from_this()](const boost::system::error_code& ec, std::size_t n) { self->onRead(ec, n); });
    }

    void onRead(const boost::system::error_code& ec, std::size_t n) {
        reading_ = false;
        if (phase_ == Phase::Closed) return;
        if (ec) { // the client left (perhaps in the middle of a frame): nothing to answer
            close();
            return;
        }
        if (phase_ == Phase::AwaitHello && !heard_ && n > 0) { // it speaks: evicted after those that do not
            heard_ = true;
            state_->heard(slot_);
        }
        if (phase_ == Phase::Closing) { // after ERROR: what the client still sends is read and dropped
            doRead();
            return;
        }
        std::span<const std::uint8_t> input(read_buffer_.data(), n);
        while (!input.empty() && phase_ < Phase::Closing) {
            const auto status = decoder_.next(input);
            if (status == ps::FrameDecoder::Status::Error) {
                protocolError(ps::errorCodeFor(decoder_.error()), std::string(ps::decodeErrorName(decoder_.error())));
                return;
            }
            if (status == ps::FrameDecoder::Status::Frame) handleFrame(decoder_.frame());
        }
        doRead(); // in Closing too: drains until the client closes or the linger ends
    }

    void handleFrame(const ps::Frame& f) {
        // Only whole frames count as life: a client trickling bytes still times out.
        read_deadline_.expires_after(state_->options.idle_timeout);
        const std::string type_name(ps::messageTypeName(f.type));
        if (phase_ == Phase::AwaitHello) {
            if (f.type == static_cast<std::uint8_t>(ps::MessageType::Error)) return close();
            if (f.type != static_cast<std::uint8_t>(ps::MessageType::Hello))
                return protocolError(ps::ErrorCode::UnexpectedMessage,
                                     "the first frame must be HELLO, not " + type_name);
            onHello(f);
            return;
        }
        if (f.version != version_)
            return protocolError(ps::ErrorCode::UnsupportedVersion, "frame of version " + std::to_string(f.version) +
                                                                        " in a version " + std::to_string(version_) +
                                                                        " session");
        switch (static_cast<ps::MessageType>(f.type)) {
        case ps::MessageType::Subscribe:
            return onSubscribe(f);
        case ps::MessageType::Heartbeat: {
            auto h = ps::decodeHeartbeat(f.payload, version_);
            if (!h) protocolError(ps::ErrorCode::MalformedFrame, h.error().message);
            return;
        }
        case ps::MessageType::Error:
            return close(); // the client gives up; it expects no answer
        case ps::MessageType::Hello:
            return protocolError(ps::ErrorCode::UnexpectedMessage, "HELLO sent twice");
        case ps::MessageType::Result:
            return protocolError(ps::ErrorCode::UnexpectedMessage, "RESULT is sent by the server only");
        }
        // An extension type (the decoder let nothing else through): skipped.
    }

    void onHello(const ps::Frame& f) {
        auto hello = ps::decodeHello(f.payload);
        if (!hello) return protocolError(ps::ErrorCode::MalformedFrame, hello.error().message);
        {
            const std::lock_guard lock(info_mutex_);
            client_name_ = hello->name;
        }
        ps::Hello ours;
        ours.capabilities = ps::kCapResults | ps::kCapRateLimit | ps::kCapValidity | ps::kCapTiming |
                            (state_->options.counters ? ps::kCapCounters : 0U);
        ours.max_version = ps::kVersion;
        heartbeat_ = heartbeatFor(hello->idle_timeout_ms);
        ours.idle_timeout_ms = clampMs(state_->options.idle_timeout);
        ours.heartbeat_interval_ms = clampMs(heartbeat_);
        ours.name = state_->options.name;
        const auto version = ps::negotiateVersion(*hello, ours);
        if (!version)
            return protocolError(ps::ErrorCode::UnsupportedVersion,
                                 "client speaks versions " + std::to_string(hello->min_version) + "-" +
                                     std::to_string(hello->max_version) + ", the reader " +
                                     std::to_string(ps::kMinVersion) + "-" + std::to_string(ps::kVersion));
        if (!state_->identify(slot_)) return evicted(); // its slot went to a newer connection meanwhile
        version_ = *version;
        if (version_ >= 2) { // the cameras, and the capability that says so
            ours.capabilities |= ps::kCapCameras;
            for (int k = 1; k <= cameraCount(); ++k)
                ours.cameras.push_back(cameraName(k));
        }
        phase_ = Phase::Ready;
        control_.push_back(encoder_.encode(ps::MessageType::Hello, ps::encodePayload(ours), version_));
        doWrite();
        armHeartbeat();
    }

    void onSubscribe(const ps::Frame& f) {
        auto sub = ps::decodeSubscribe(f.payload, version_);
        if (!sub) // a value out of range is an invalid request; fields cut short, a malformed frame
            return protocolError(f.payload.size() < 8 ||
                                         (version_ >= 2 && f.payload.size() < 12 && f.payload.size() > 8)
                                     ? ps::ErrorCode::MalformedFrame
                                     : ps::ErrorCode::InvalidRequest,
                                 sub.error().message);
        if (phase_ == Phase::Draining) return; // the queue is going out as it was asked for
        // Version 1 has no camera: camera 1's results. Version 2: those asked for (0: every one).
        CameraSet cameras = CameraSet::only(1);
        if (version_ >= 2) {
            const std::uint32_t have = cameraCount() >= 32 ? 0xFFFFFFFFU : (1U << cameraCount()) - 1;
            if (const std::uint32_t unknown = sub->cameras & ~have; unknown != 0)
                return protocolError(ps::ErrorCode::InvalidRequest, "SUBSCRIBE asks for camera " +
                                                                        std::to_string(std::countr_zero(unknown) + 1) +
                                                                        ", which the reader does not run (it runs " +
                                                                        std::to_string(cameraCount()) + ")");
            cameras = sub->cameras == 0 ? CameraSet::all() : CameraSet::fromBits(sub->cameras);
        }
        min_interval_ = std::chrono::milliseconds(sub->min_interval_ms);
        groups_ = static_cast<std::uint8_t>(sub->groups & ps::kAllGroups);
        if (subscription_) subscription_->setCameras(cameras);
        if (!subscription_) {
            gate_ = std::make_shared<NotifyGate>();
            gate_->session = weak_from_this();
            gate_->executor = socket_.get_executor();
            // Without the pixels: a slow subscriber's full queue must not hold camera images.
            subscription_ = state_->bus.subscribe(
                state_->options.queue_capacity,
                [gate = gate_] {
                    const std::lock_guard lock(gate->mutex);
                    if (!gate->open || gate->pending.exchange(true)) return;
                    asio::post(gate->executor, [weak = gate->session] {
                        if (auto s = weak.lock()) s->onQueued();
                    });
                },
                Pixels::Drop, cameras);
        }
        {
            const std::lock_guard lock(info_mutex_);
            info_subscription_ = subscription_;
            info_cameras_ = cameras.bits();
        }
        phase_ = Phase::Streaming;
        subscribed_ = true;
        doWrite();
    }

    // The next RESULT frame from the subscription, or nothing when none is queued.
    std::vector<std::uint8_t> nextResultFrame() {
        for (;;) {
            // Read before the pop: every drop counted here was of a result older than the one popped.
            const std::uint64_t dropped_now = subscription_->dropped();
            const ResultPtr r = subscription_->tryPop();
            if (!r) return {};
            const auto now = Clock::now();
            // Too old to be of use (a client that paused): dropped and counted like a queue drop,
            // so that what it reads next is recent. Not while draining: a stop sends what was queued.
            const auto max_age = state_->options.max_result_age;
            if (phase_ != Phase::Draining && max_age.count() > 0 &&
                r->frame.capture_time.time_since_epoch().count() != 0 && now - r->frame.capture_time > max_age) {
                ++aged_;
                continue;
            }
            // Draining, the last queued result goes out whatever the interval: the client ends on
            // the newest result there was.
            const bool last = phase_ == Phase::Draining && subscription_->queued() == 0;
            if (!last && min_interval_.count() > 0 && any_result_sent_ && now - last_result_sent_ < min_interval_) {
                ++skipped_since_last_;
                ++skipped_;
                continue;
            }
            ps::ResultMessage m;
            m.result = readerResultFromFrame(*r);
            m.groups = groups_;
            if ((groups_ & ps::kGroupCounters) != 0 && state_->options.counters)
                m.counters = state_->options.counters(r->camera_number);
            if (version_ >= 2)
                m.camera = ps::ResultCamera{static_cast<std::uint8_t>(r->camera_number), cameraName(r->camera_number)};
            if ((groups_ & ps::kGroupTiming) != 0) {
                ps::ResultTiming t;
                t.reader_state = readerState(r->camera_number);
                t.clock = clockSync();
                t.sent_mono_ms = protocol::monotonicMs();
                t.age_ms = protocol::resultAgeMs(m.result.capture_mono_ms, t.sent_mono_ms);
                m.timing = t;
            }
            const std::uint64_t newly = dropped_now + aged_ - dropped_reported_;
            m.dropped =
                static_cast<std::uint32_t>(std::min<std::uint64_t>(newly, std::numeric_limits<std::uint32_t>::max()));
            dropped_reported_ = dropped_now + aged_;
            state_->results_dropped += newly;
            m.skipped = skipped_since_last_;
            skipped_since_last_ = 0;
            last_result_sent_ = now;
            any_result_sent_ = true;
            ++sent_;
            ++state_->results_sent;
            return encoder_.encode(ps::MessageType::Result, ps::encodePayload(m), version_);
        }
    }

    void doWrite() {
        if (writing_ || phase_ == Phase::Closed) return;
        if (!control_.empty()) {
            out_ = std::move(control_.front());
            control_.pop_front();
        } else if (phase_ == Phase::Streaming || phase_ == Phase::Draining) {
            out_ = nextResultFrame();
            if (out_.empty()) {
                // Drained: every result published before now has left (or was dropped and counted).
                if (phase_ == Phase::Draining)
                    sendErrorAndClose(ps::ErrorCode::ShuttingDown, "the reader is shutting down", false);
                return;
            }
        } else {
            return;
        }
        writing_ = true;
        queued_at_write_ = unacknowledged();
        write_deadline_.expires_after(state_->options.write_timeout);
        asio::async_write(
            socket_, asio::buffer(out_),
            [self = shared_from_this()](const boost::system::error_code& ec, std::size_t) { self->onWrite(ec); });
    }

    void onWrite(const boost::system::error_code& ec) {
        writing_ = false;
        if (phase_ == Phase::Closed) return;
        write_deadline_.expires_at(Clock::time_point::max());
        if (ec) return close();
        last_sent_ = Clock::now();
        if (phase_ == Phase::Closing && control_.empty()) return lingerAfterError();
        doWrite();
    }

    // The ERROR is out: half-close, then read and drop what the client still sends until it closes
    // (or kLinger passes). Closing with unread bytes would send a reset that can destroy the ERROR
    // before the client reads it.
    void lingerAfterError() {
        boost::system::error_code ignored;
        socket_.shutdown(tcp::socket::shutdown_send, ignored);
        read_deadline_.expires_after(kLinger);
        if (!reading_) doRead();
    }

    void protocolError(ps::ErrorCode code, const std::string& message) { sendErrorAndClose(code, message, true); }

    void drainThenClose() {
        if (phase_ != Phase::Streaming) {
            sendErrorAndClose(ps::ErrorCode::ShuttingDown, "the reader is shutting down", false);
            return;
        }
        phase_ = Phase::Draining;
        // The heartbeat timer is free from now on: it bounds the drain.
        heartbeat_timer_.expires_after(state_->options.shutdown_drain);
        heartbeat_timer_.async_wait(
            [self = shared_from_this()](const boost::system::error_code& ec) { self->onDrainDeadline(ec); });
        doWrite();
    }

    void onDrainDeadline(const boost::system::error_code& ec) {
        if (ec || phase_ != Phase::Draining) return;
        // A client too slow to take its queue in time: the rest is dropped, counted and said.
        const std::size_t left = subscription_->queued();
        state_->results_dropped += left;
        sendErrorAndClose(ps::ErrorCode::ShuttingDown,
                          "the reader is shutting down (" + std::to_string(left) + " queued results not sent)", false);
    }

    void evicted() {
        if (phase_ >= Phase::Closing) return;
        slot_ = 0; // the server took it back already
        sendErrorAndClose(ps::ErrorCode::TooManyConnections,
                          "closed before its HELLO, to make room for a newer connection", false);
    }

    // ERROR is the last frame: nothing is read or sent after it, and the connection closes once
    // it is out (or write_timeout passed).
    void sendErrorAndClose(ps::ErrorCode code, const std::string& message, bool client_fault) {
        if (phase_ >= Phase::Closing) return;
        if (client_fault) ++state_->protocol_errors;
        phase_ = Phase::Closing;
        giveBackSlot(); // on its way out: it serves nothing more, and a newcomer may have its slot
        closeGate();
        control_.clear();
        const std::uint8_t version = version_ == 0 ? ps::kMinVersion : version_; // before HELLO: the lowest
        control_.push_back(
            encoder_.encode(ps::MessageType::Error,
                            ps::encodePayload(ps::ErrorMessage{static_cast<std::uint16_t>(code), message}), version));
        read_deadline_.expires_at(Clock::time_point::max()); // write_timeout bounds the ERROR's way out
        heartbeat_timer_.cancel();
        doWrite();
    }

    void close() {
        if (phase_ == Phase::Closed) return;
        phase_ = Phase::Closed;
        giveBackSlot(); // before the socket closes: see the header
        closeGate();
        if (subscription_) {
            const std::uint64_t dropped_now = subscription_->dropped() + aged_;
            state_->results_dropped += dropped_now - dropped_reported_;
            dropped_reported_ = dropped_now;
        }
        boost::system::error_code ignored;
        read_deadline_.cancel();
        write_deadline_.cancel();
        heartbeat_timer_.cancel();
        socket_.shutdown(tcp::socket::shutdown_both, ignored);
        socket_.close(ignored);
    }

    void giveBackSlot() {
        if (slot_ != 0) state_->release(std::exchange(slot_, 0));
    }

    void closeGate() {
        if (gate_) {
            const std::lock_guard lock(gate_->mutex);
            gate_->open = false;
        }
        if (subscription_) subscription_->close();
    }

    [[nodiscard]] std::uint16_t readerState(int camera) const {
        return state_->options.reader_state ? state_->options.reader_state(camera) : std::uint16_t{0};
    }
    [[nodiscard]] int cameraCount() const {
        return std::max(1, static_cast<int>(std::min(state_->options.cameras.size(), ps::kMaxCameras)));
    }
    [[nodiscard]] std::string cameraName(int camera) const {
        const auto& names = state_->options.cameras;
        return camera >= 1 && static_cast<std::size_t>(camera) <= names.size()
                   ? names[static_cast<std::size_t>(camera - 1)]
                   : "camera" + std::to_string(camera);
    }
    [[nodiscard]] protocol::ClockSync clockSync() const {
        return state_->options.clock_sync ? state_->options.clock_sync() : protocol::ClockSync::Unknown;
    }

    static std::uint32_t clampMs(std::chrono::milliseconds d) {
        return static_cast<std::uint32_t>(
            std::clamp<std::int64_t>(d.count(), 0, std::numeric_limits<std::uint32_t>::max()));
    }
    static std::uint64_t wallMs() {
        return static_cast<std::uint64_t>(
            std::chrono::duration_cast<std::chrono::milliseconds>(std::chrono::system_clock::now().time_since_epoch())
                .count());
    }

    tcp::socket socket_;
    std::shared_ptr<StreamServerState> state_;
    std::uint64_t slot_ = 0; // its slot in the server's table; 0: refused, evicted, closing or closed
    std::string refusal_;    // the ERROR a refused connection gets
    bool heard_ = false;
    asio::steady_timer read_deadline_, write_deadline_, heartbeat_timer_;
    std::array<std::uint8_t, 4096> read_buffer_{};
    ps::FrameDecoder decoder_;
    ps::FrameEncoder encoder_;
    Phase phase_ = Phase::AwaitHello;
    std::uint8_t version_ = 0;
    std::deque<std::vector<std::uint8_t>> control_; // HELLO, HEARTBEAT, ERROR: a few at most
    std::vector<std::uint8_t> out_;                 // the frame being written
    int queued_at_write_ = -1;                      // unacknowledged() when its write began or last moved
    bool writing_ = false;
    bool reading_ = false;
    static constexpr std::chrono::milliseconds kLinger{1000};
    static constexpr std::chrono::milliseconds kMinHeartbeat{100}; // however short a client's idle timeout
    std::chrono::milliseconds heartbeat_{0};                       // this session's period (0: none); at HELLO
    Clock::time_point last_sent_ = Clock::now();
    std::shared_ptr<Subscription> subscription_;
    std::shared_ptr<NotifyGate> gate_;
    std::chrono::milliseconds min_interval_{0};
    std::uint8_t groups_ = ps::kAllGroups;
    Clock::time_point last_result_sent_;
    bool any_result_sent_ = false;
    std::uint64_t dropped_reported_ = 0; // queue drops + aged_ told to the client (or counted at close)
    std::uint64_t aged_ = 0;             // results dropped for max_result_age
    std::uint32_t skipped_since_last_ = 0;

    std::string peer_;
    mutable std::mutex info_mutex_; // guards client_name_, info_subscription_ and info_cameras_
    std::string client_name_;
    std::shared_ptr<Subscription> info_subscription_;
    std::uint32_t info_cameras_ = 0;
    std::atomic<bool> subscribed_{false};
    std::atomic<std::uint64_t> sent_{0}, skipped_{0};
};

void StreamServerState::accept() {
    acceptor.async_accept(asio::make_strand(io),
                          [this, keep = shared_from_this()](const boost::system::error_code& ec, tcp::socket socket) {
                              onAccept(ec, std::move(socket));
                          });
}

void StreamServerState::onAccept(const boost::system::error_code& ec, tcp::socket socket) {
    if (stopped || !acceptor.is_open()) return;
    if (ec) {
        // Out of descriptors or a connection reset before accept: try again shortly, without spinning.
        retry_timer.expires_after(std::chrono::milliseconds(100));
        retry_timer.async_wait([this, keep = shared_from_this()](const boost::system::error_code& e) {
            if (!e && !stopped) accept();
        });
        return;
    }
    ++accepted;
    boost::system::error_code peer_ec;
    const tcp::endpoint peer = socket.remote_endpoint(peer_ec);
    if (peer_ec) { // reset before it was accepted: nothing to serve
        socket.close(peer_ec);
        accept();
        return;
    }
    asio::ip::address address = peer.address();
    if (address.is_v6() && address.to_v6().is_v4_mapped())
        address = asio::ip::make_address_v4(asio::ip::v4_mapped, address.to_v6());
    auto session = std::make_shared<StreamSession>(std::move(socket), shared_from_this(), peer);
    std::vector<std::shared_ptr<StreamSession>> evicted_sessions; // released after the lock: see the header
    {
        const std::lock_guard lock(mutex);
        if (stopped) return; // stop() has collected the sessions to end already: this one is not served
        switch (admit(address, evicted_sessions)) {
        case Admission::Admit: {
            const std::uint64_t id = next_slot++;
            slots.emplace(id, Slot{session, address, session->nativeHandle(), Clock::now(), false, false});
            ++unidentified;
            session->admitted(id);
            break;
        }
        case Admission::RefuseFull:
            ++refused;
            session->refuse("the reader serves " + std::to_string(options.max_connections) +
                            " stream connections at most");
            break;
        case Admission::RefuseAddress:
            ++refused;
            ++refused_per_address;
            session->refuse("the reader serves " + std::to_string(options.max_per_address) +
                            " stream connections from one address at most");
            break;
        }
    }
    for (const auto& e : evicted_sessions)
        e->evict();
    session->start();
    accept();
}

bool StreamServerState::capsAddress(const asio::ip::address& address) const {
    return options.max_per_address > 0 && (options.per_address_on_loopback || !address.is_loopback());
}

// The next new connection from `address`: which unidentified ones make room for it, and whether
// it gets a slot.
Admission StreamServerState::admit(const asio::ip::address& address,
                                   std::vector<std::shared_ptr<StreamSession>>& evicted_sessions) {
    if (capsAddress(address)) {
        const auto same = static_cast<std::size_t>(
            std::count_if(slots.begin(), slots.end(), [&](const auto& s) { return s.second.address == address; }));
        if (same >= options.max_per_address) {
            const auto v = victim(&address, false);
            if (v == slots.end()) return Admission::RefuseAddress; // every one of them identified
            evict(v, evicted_sessions);
        }
    }
    if (unidentified >= options.max_unidentified) {
        const auto v = victim(nullptr, true);
        if (v != slots.end()) evict(v, evicted_sessions);
    }
    if (slots.size() >= options.max_connections) {
        const auto v = victim(nullptr, false);
        if (v == slots.end()) return Admission::RefuseFull; // every slot holds an identified client
        evict(v, evicted_sessions);
    }
    return Admission::Admit;
}

// The unidentified connection to close first (slots.end(): none): one that has sent nothing
// before one that has, then from the address with the most unidentified connections, then the
// oldest. `only`: from that address alone. `quota`: only one that sent nothing and is older than
// eviction_grace.
std::map<std::uint64_t, Slot>::iterator StreamServerState::victim(const asio::ip::address* only, bool quota) {
    std::map<asio::ip::address, std::size_t> per_address;
    for (const auto& [id, slot] : slots)
        if (!slot.identified) ++per_address[slot.address];
    const auto now = Clock::now();
    auto best = slots.end();
    bool best_speaks = false;
    std::size_t best_count = 0;
    for (auto it = slots.begin(); it != slots.end(); ++it) {
        const Slot& slot = it->second;
        if (slot.identified || (only != nullptr && slot.address != *only)) continue;
        int pending = 0; // bytes in its socket that its session has not read yet
        const bool speaks = slot.heard || (::ioctl(slot.fd, FIONREAD, &pending) == 0 && pending > 0);
        if (quota && (speaks || now - slot.since < options.eviction_grace)) continue;
        const std::size_t count = per_address[slot.address];
        // In slot order: a later one wins only by sending nothing where the best did, or by its
        // address's larger count.
        if (best == slots.end() || (best_speaks && !speaks) || (best_speaks == speaks && count > best_count)) {
            best = it;
            best_speaks = speaks;
            best_count = count;
        }
    }
    return best;
}

void StreamServerState::evict(std::map<std::uint64_t, Slot>::iterator it,
                              std::vector<std::shared_ptr<StreamSession>>& out) {
    if (auto s = it->second.session.lock()) out.push_back(std::move(s));
    --unidentified;
    slots.erase(it);
    ++evicted;
}

bool StreamServerState::identify(std::uint64_t slot) {
    const std::lock_guard lock(mutex);
    const auto it = slots.find(slot);
    if (it == slots.end()) return false;
    if (!it->second.identified) {
        it->second.identified = true;
        --unidentified;
    }
    return true;
}

void StreamServerState::heard(std::uint64_t slot) {
    const std::lock_guard lock(mutex);
    if (const auto it = slots.find(slot); it != slots.end()) it->second.heard = true;
}

void StreamServerState::release(std::uint64_t slot) {
    const std::lock_guard lock(mutex);
    const auto it = slots.find(slot);
    if (it == slots.end()) return;
    if (!it->second.identified) --unidentified;
    slots.erase(it);
}

void StreamServerState::stopOnStrand() {
    boost::system::error_code ignored;
    acceptor.close(ignored);
    retry_timer.cancel();
}

} // namespace detail

StreamServer::StreamServer(asio::io_context& io, ResultBus& bus, tcp::endpoint endpoint, StreamServerOptions options)
    : state_(std::make_shared<detail::StreamServerState>(io, bus, std::move(endpoint), std::move(options))) {}

StreamServer::~StreamServer() {
    try {
        stop();
    } catch (...) { // NOLINT(bugprone-empty-catch): only allocation can fail here, and a destructor must not throw
    }
}

Status StreamServer::start() {
    detail::StreamServerState& s = *state_;
    const std::lock_guard lock(s.mutex);
    if (s.started) return invalidArgument("the stream server was already started");
    if (s.options.max_connections == 0 || s.options.max_unidentified == 0 || s.options.queue_capacity == 0)
        return invalidArgument(
            "stream server: max_connections, max_unidentified and queue_capacity must be at least 1");
    boost::system::error_code ec;
    const std::string where = s.endpoint.address().to_string() + ":" + std::to_string(s.endpoint.port());
    s.acceptor.open(s.endpoint.protocol(), ec);
    if (!ec) s.acceptor.set_option(tcp::acceptor::reuse_address(true), ec);
    if (!ec) s.acceptor.bind(s.endpoint, ec);
    if (!ec) s.acceptor.listen(asio::socket_base::max_listen_connections, ec);
    if (ec) {
        boost::system::error_code ignored;
        s.acceptor.close(ignored);
        return ioError("cannot listen for the stream on " + where + ": " + ec.message() +
                       (s.endpoint.port() != 0 && s.endpoint.port() < 1024
                            ? " (ports below 1024 need CAP_NET_BIND_SERVICE)"
                            : ""));
    }
    s.local = s.acceptor.local_endpoint(ec);
    s.started = true;
    asio::post(s.strand, [state = state_] { state->accept(); });
    return Done{};
}

void StreamServer::stop() {
    detail::StreamServerState& s = *state_;
    if (s.stopped.exchange(true)) return;
    asio::post(s.strand, [state = state_] { state->stopOnStrand(); });
    std::vector<std::shared_ptr<detail::StreamSession>> live;
    {
        const std::lock_guard lock(s.mutex);
        for (const auto& [id, slot] : s.slots)
            if (auto session = slot.session.lock()) live.push_back(std::move(session));
    }
    for (const auto& session : live)
        session->shutdown();
}

tcp::endpoint StreamServer::localEndpoint() const {
    const std::lock_guard lock(state_->mutex);
    return state_->local;
}

std::size_t StreamServer::sessionsAlive() const { return state_->sessions.load(); }

StreamServerStats StreamServer::stats() const {
    const detail::StreamServerState& s = *state_;
    StreamServerStats out;
    out.accepted = s.accepted;
    out.refused = s.refused;
    out.refused_per_address = s.refused_per_address;
    out.evicted = s.evicted;
    out.protocol_errors = s.protocol_errors;
    out.timeouts = s.timeouts;
    out.results_sent = s.results_sent;
    out.results_dropped = s.results_dropped;
    const std::lock_guard lock(s.mutex);
    out.active = s.slots.size();
    out.unidentified = s.unidentified;
    return out;
}

std::vector<StreamSessionInfo> StreamServer::sessions() const {
    std::vector<std::shared_ptr<detail::StreamSession>> live;
    {
        const std::lock_guard lock(state_->mutex);
        for (const auto& [id, slot] : state_->slots)
            if (auto session = slot.session.lock()) live.push_back(std::move(session));
    }
    std::vector<StreamSessionInfo> out;
    out.reserve(live.size());
    for (const auto& session : live)
        out.push_back(session->info());
    return out;
}

} // namespace fima::server
