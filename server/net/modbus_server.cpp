#include "server/net/modbus_server.hpp"

#include <modbus/modbus.h>

#include <algorithm>
#include <arpa/inet.h>
#include <array>
#include <cerrno>
#include <map>
#include <netinet/in.h>
#include <new>
#include <poll.h>
#include <sys/ioctl.h>
#include <sys/socket.h>
#include <sys/time.h>
#include <unistd.h>
#include <vector>

namespace fima::server {
namespace mb = protocol::modbus;

namespace {

std::uint16_t be16(const std::uint8_t* p) { return static_cast<std::uint16_t>((p[0] << 8) | p[1]); }

// Sends the reply `pdu` to `query` with its MBAP header: the request's transaction id and unit.
bool sendReply(int fd, std::span<const std::uint8_t> query, std::span<const std::uint8_t> pdu) {
    std::array<std::uint8_t, mb::kMaxAdu> reply{};
    const std::size_t length = 1 + pdu.size(); // the unit id and the PDU
    reply[0] = query[0];
    reply[1] = query[1];
    reply[4] = static_cast<std::uint8_t>(length >> 8);
    reply[5] = static_cast<std::uint8_t>(length & 0xFFU);
    reply[6] = query[6];
    std::copy(pdu.begin(), pdu.end(), reply.begin() + 7);
    const std::size_t size = 6 + length;
    return send(fd, reply.data(), size, MSG_NOSIGNAL) == static_cast<ssize_t>(size);
}

} // namespace

ModbusServer::ModbusServer(ModbusOptions options, ModbusCallbacks callbacks)
    : options_(std::move(options)), callbacks_(std::move(callbacks)),
      units_(static_cast<std::size_t>(std::clamp(options_.cameras, 1, 255))),
      map_(modbus_mapping_new_start_address(0, 0, 0, 0, 0, mb::kControlEnd, 0, mb::kResultRegisters)) {
    if (map_ == nullptr) throw std::bad_alloc();
    for (auto& u : units_)
        u.refresh();
}

ModbusServer::~ModbusServer() {
    stop();
    modbus_mapping_free(map_);
}

Status ModbusServer::start() {
    if (thread_.joinable()) return invalidArgument("the Modbus server is already running");
    if (options_.port < 0 || options_.port > 65535) {
        return invalidArgument("Modbus port " + std::to_string(options_.port) + " is not in 0-65535");
    }
    if (options_.max_clients < 1) return invalidArgument("Modbus max_clients must be at least 1");
    if (options_.max_per_address < 0) return invalidArgument("Modbus max_per_address must not be negative");
    if (options_.cameras < 1 || options_.cameras > 255) {
        return invalidArgument("Modbus serves 1 to 255 cameras (unit ids), not " + std::to_string(options_.cameras));
    }
    in_addr probe{};
    if (inet_pton(AF_INET, options_.bind_address.c_str(), &probe) != 1) {
        return invalidArgument("Modbus bind address '" + options_.bind_address + "' is not an IPv4 address");
    }
    modbus_t* ctx = modbus_new_tcp(options_.bind_address.c_str(), options_.port);
    if (ctx == nullptr) return ioError(std::string("cannot create the Modbus context: ") + modbus_strerror(errno));
    const int listen_socket = modbus_tcp_listen(ctx, options_.max_clients);
    if (listen_socket < 0) {
        const std::string why = modbus_strerror(errno);
        modbus_free(ctx);
        return ioError("cannot listen for Modbus on " + options_.bind_address + ":" + std::to_string(options_.port) +
                       ": " + why + (options_.port < 1024 ? " (ports below 1024 need CAP_NET_BIND_SERVICE)" : ""));
    }
    sockaddr_in addr{};
    socklen_t len = sizeof addr;
    if (getsockname(listen_socket, reinterpret_cast<sockaddr*>(&addr), &len) == 0) bound_port_ = ntohs(addr.sin_port);
    if (pipe(wake_pipe_) != 0) {
        close(listen_socket);
        modbus_free(ctx);
        return ioError(std::string("cannot create a pipe: ") + modbus_strerror(errno));
    }
    stopping_ = false;
    thread_ = std::thread([this, ctx, listen_socket] {
        modbus_set_indication_timeout(ctx, 0, 100000);
        const auto byte_us = static_cast<std::uint32_t>(std::chrono::microseconds(options_.byte_timeout).count());
        modbus_set_byte_timeout(ctx, byte_us / 1000000, byte_us % 1000000);
        modbus_set_response_timeout(ctx, byte_us / 1000000, byte_us % 1000000);
        run(listen_socket, ctx);
        modbus_free(ctx);
    });
    return Done{};
}

void ModbusServer::stop() {
    if (!thread_.joinable()) return;
    stopping_ = true;
    const char byte = 1;
    [[maybe_unused]] const auto n = write(wake_pipe_[1], &byte, 1);
    thread_.join();
    close(wake_pipe_[0]);
    close(wake_pipe_[1]);
    wake_pipe_[0] = wake_pipe_[1] = -1;
}

namespace {

// A result without its reading: what a PLC sees while the camera delivers nothing.
void clearReading(protocol::ReaderResult& r) {
    protocol::ReaderResult none;
    none.sequence = r.sequence;
    none.capture_time_ms = r.capture_time_ms;
    none.capture_mono_ms = r.capture_mono_ms; // its age keeps growing: the PLC sees it is old
    none.frame_number = r.frame_number;
    none.latency_ms = r.latency_ms;
    none.image_white = r.image_white; // what the camera last showed stays: it says why
    none.image_noise = r.image_noise;
    r = std::move(none);
}

} // namespace

void ModbusServer::updateCamera(std::size_t camera, const protocol::ReaderResult& result,
                                const protocol::ReaderCounters& counters) {
    const std::lock_guard lock(mutex_);
    if (camera >= units_.size()) return;
    Unit& u = units_[camera];
    // Overrun only means something once the PLC uses the handshake (it acknowledged once).
    if (u.flags.result_available && u.handshake_used) u.flags.overrun = true;
    u.result = result;
    if (!u.flags.ready) clearReading(u.result);
    u.counters = counters;
    u.flags.result_available = true;
    u.refresh();
}

void ModbusServer::updateCameraCounters(std::size_t camera, const protocol::ReaderCounters& counters) {
    const std::lock_guard lock(mutex_);
    if (camera >= units_.size()) return;
    units_[camera].counters = counters;
    units_[camera].refresh();
}

void ModbusServer::setCameraFlags(std::size_t camera, bool ready, bool fault, bool light_on, bool finished,
                                  bool image_degraded) {
    const std::lock_guard lock(mutex_);
    if (camera >= units_.size()) return;
    Unit& u = units_[camera];
    u.flags.ready = ready;
    u.flags.image_degraded = image_degraded;
    u.flags.fault = fault;
    u.flags.light_on = light_on;
    u.flags.finished = finished;
    u.control[mb::kLight - mb::kControlStart] = light_on ? 1 : 0; // reads the light as it is
    if (!ready) clearReading(u.result);
    u.refresh();
}

std::size_t ModbusServer::cameraOf(std::uint8_t unit_id) const {
    return unit_id >= 1 && unit_id <= units_.size() ? unit_id - 1U : 0U;
}

ModbusStats ModbusServer::stats() const {
    const std::lock_guard lock(mutex_);
    return stats_;
}

void ModbusServer::Unit::refresh() { image = mb::encode(result, counters, flags); }

void ModbusServer::run(int listen_socket, modbus_t* ctx) {
    using Clock = std::chrono::steady_clock;
    struct Client {
        std::uint32_t address = 0; // IPv4, host order
        std::uint64_t order = 0;   // of admission
        Clock::time_point since;   // accepted
        Clock::time_point last;    // last request (or accept)
        bool spoke = false;        // sent a whole Modbus request
        // Bytes received and not yet framed: at most one ADU's worth (mb::kMaxAdu), since whole
        // frames are answered as soon as they are in. `partial_since`: when the oldest of them came.
        std::vector<std::uint8_t> pending;
        Clock::time_point partial_since;
    };
    std::map<int, Client> clients; // by socket
    std::uint64_t next_order = 0;
    std::vector<pollfd> fds;
    auto drop = [&](int fd) {
        close(fd);
        clients.erase(fd);
    };
    auto capped = [&](std::uint32_t address) {
        return options_.max_per_address > 0 && (options_.per_address_on_loopback || (address >> 24) != 127);
    };
    enum class Kind : std::uint8_t { None, Silent, Idle };
    // The connection to close for a newcomer (`only`: from that address): one that never sent a
    // request (no bytes waiting before some, the address with the most such, the oldest), else the
    // client silent longest if it has been for evict_idle_after.
    auto victim = [&](const std::uint32_t* only, Clock::time_point now) -> std::pair<int, Kind> {
        std::map<std::uint32_t, int> silent_per_address;
        for (const auto& [fd, c] : clients)
            if (!c.spoke) ++silent_per_address[c.address];
        int best = -1;
        bool best_waiting = false;
        int best_count = 0;
        std::uint64_t best_order = 0;
        for (const auto& [fd, c] : clients) {
            if (c.spoke || (only != nullptr && c.address != *only)) continue;
            int pending = 0;
            const bool waiting = ioctl(fd, FIONREAD, &pending) == 0 && pending > 0; // its first request, maybe
            const int count = silent_per_address[c.address];
            const bool better =
                best < 0 || (best_waiting && !waiting) ||
                (best_waiting == waiting && (count > best_count || (count == best_count && c.order < best_order)));
            if (better) {
                best = fd;
                best_waiting = waiting;
                best_count = count;
                best_order = c.order;
            }
        }
        if (best >= 0) return {best, Kind::Silent};
        if (options_.evict_idle_after.count() <= 0) return {-1, Kind::None};
        for (const auto& [fd, c] : clients) {
            if (only != nullptr && c.address != *only) continue;
            if (now - c.last >= options_.evict_idle_after && (best < 0 || c.last < clients.at(best).last)) best = fd;
        }
        return {best, best < 0 ? Kind::None : Kind::Idle};
    };
    auto evict = [&](std::pair<int, Kind> v) {
        drop(v.first);
        const std::lock_guard lock(mutex_);
        ++(v.second == Kind::Silent ? stats_.evicted : stats_.evicted_idle);
    };
    while (!stopping_) {
        fds.clear();
        fds.push_back({wake_pipe_[0], POLLIN, 0});
        fds.push_back({listen_socket, POLLIN, 0});
        for (const auto& [fd, c] : clients)
            fds.push_back({fd, POLLIN, 0});
        const int n = poll(fds.data(), fds.size(), kPollMs);
        if (n < 0 && errno != EINTR) break;
        if (stopping_ || (fds[0].revents & POLLIN) != 0) break;
        const auto now = Clock::now();
        if ((fds[1].revents & POLLIN) != 0) {
            int s = listen_socket;
            const int fd = modbus_tcp_accept(ctx, &s);
            sockaddr_in peer{};
            socklen_t len = sizeof peer;
            if (fd >= 0 && getpeername(fd, reinterpret_cast<sockaddr*>(&peer), &len) != 0) {
                close(fd); // reset before it was accepted
            } else if (fd >= 0) {
                const std::uint32_t address = ntohl(peer.sin_addr.s_addr);
                bool refuse = false;
                bool per_address = false;
                if (capped(address)) {
                    const auto same = std::count_if(clients.begin(), clients.end(),
                                                    [&](const auto& c) { return c.second.address == address; });
                    if (same >= options_.max_per_address) {
                        const auto v = victim(&address, now);
                        if (v.first < 0)
                            refuse = per_address = true;
                        else
                            evict(v);
                    }
                }
                if (!refuse && static_cast<int>(clients.size()) >= options_.max_clients) {
                    const auto v = victim(nullptr, now);
                    if (v.first < 0)
                        refuse = true;
                    else
                        evict(v);
                }
                const std::lock_guard lock(mutex_);
                if (refuse) {
                    close(fd);
                    ++stats_.refused_connections;
                    if (per_address) ++stats_.refused_per_address;
                } else {
                    const auto us =
                        std::chrono::duration_cast<std::chrono::microseconds>(options_.send_timeout).count();
                    const timeval tv{static_cast<time_t>(us / 1000000), static_cast<suseconds_t>(us % 1000000)};
                    setsockopt(fd, SOL_SOCKET, SO_SNDTIMEO, &tv, sizeof tv);
                    clients[fd] = Client{address, next_order++, now, now, false, {}, now};
                    ++stats_.connections;
                }
            }
        }
        for (std::size_t i = 2; i < fds.size(); ++i) {
            const int fd = fds[i].fd;
            const auto it = clients.find(fd);
            if (it == clients.end()) continue; // closed above to make room: its number may be taken again
            if ((fds[i].revents & (POLLERR | POLLHUP | POLLNVAL)) != 0 && (fds[i].revents & POLLIN) == 0) {
                drop(fd);
                continue;
            }
            if ((fds[i].revents & POLLIN) == 0) continue;
            if (!receive(ctx, fd, it->second.pending, it->second.partial_since, it->second.spoke, now)) {
                drop(fd); // closed, or a frame that cannot be Modbus TCP
                continue;
            }
            it->second.last = now;
        }
        int unidentified = 0;
        for (auto it = clients.begin(); it != clients.end();) {
            const Client& c = it->second;
            const bool first_late = !c.spoke && now - c.since > options_.first_request_timeout;
            const bool idle = c.spoke && now - c.last > options_.idle_timeout;
            // Stopped in the middle of a request: what follows could never be framed right.
            const bool stalled = !c.pending.empty() && now - c.partial_since > options_.byte_timeout;
            if (first_late || idle || stalled) {
                {
                    // Counted before the close: whoever sees the connection end sees it counted.
                    const std::lock_guard lock(mutex_);
                    ++(first_late ? stats_.first_request_timeouts
                                  : (stalled ? stats_.incomplete_requests : stats_.idle_timeouts));
                }
                close(it->first);
                it = clients.erase(it);
            } else {
                unidentified += c.spoke ? 0 : 1;
                ++it;
            }
        }
        const std::lock_guard lock(mutex_);
        stats_.clients = static_cast<int>(clients.size());
        stats_.unidentified = unidentified;
    }
    for (const auto& [fd, c] : clients)
        close(fd);
    close(listen_socket);
}

bool ModbusServer::receive(modbus_t* ctx, int fd, std::vector<std::uint8_t>& pending,
                           std::chrono::steady_clock::time_point& partial_since, bool& spoke,
                           std::chrono::steady_clock::time_point now) {
    std::array<std::uint8_t, mb::kMaxAdu> in{};
    const std::size_t room = mb::kMaxAdu - pending.size(); // > 0: a whole frame never stays
    const ssize_t n = recv(fd, in.data(), room, MSG_DONTWAIT);
    if (n == 0) return false; // the client closed
    if (n < 0) return errno == EAGAIN || errno == EWOULDBLOCK || errno == EINTR;
    if (pending.empty()) partial_since = now;
    pending.insert(pending.end(), in.begin(), in.begin() + n);
    modbus_set_socket(ctx, fd);
    std::size_t used = 0;
    for (;;) {
        const auto cut = mb::cutFrame(std::span(pending).subspan(used));
        if (cut.status == mb::Cut::Status::Invalid) {
            const std::lock_guard lock(mutex_);
            ++stats_.malformed_frames;
            return false;
        }
        if (cut.status == mb::Cut::Status::Incomplete) break;
        const auto adu = std::span<const std::uint8_t>(pending).subspan(used, cut.size);
        used += cut.size;
        // A whole Modbus request (protocol identifier 0) admits the connection for good.
        if (adu[2] == 0 && adu[3] == 0) spoke = true;
        if (!answer(ctx, adu)) return false;
    }
    pending.erase(pending.begin(), pending.begin() + static_cast<std::ptrdiff_t>(used));
    if (used > 0 && !pending.empty()) partial_since = now; // the next request has begun
    return true;
}

bool ModbusServer::answer(modbus_t* ctx, std::span<const std::uint8_t> query) {
    modbus_mapping_t* map = map_;
    const int header = modbus_get_header_length(ctx);
    // Shorter than the MBAP header and a function code: modbus_receive never gives one; there is
    // nothing to answer (an exception reply echoes the header).
    if (query.size() < static_cast<std::size_t>(header) + 1) return true;
    // A protocol identifier other than 0 says the frame is not Modbus (MBAP header, Modbus
    // Messaging on TCP/IP): nothing is done and nothing answered. (libmodbus would act on it: a
    // control write with identifier 0x40 switched the light; found by fuzz_modbus_request.)
    if (query[2] != 0 || query[3] != 0) {
        const std::lock_guard lock(mutex_);
        ++stats_.not_modbus;
        return true;
    }
    const auto problem = mb::checkRequest(query);
    const std::size_t camera = cameraOf(query[6]); // the MBAP header's unit identifier
    {
        const std::lock_guard lock(mutex_);
        ++stats_.requests;
        if (problem) ++stats_.exceptions;
        if (!problem) {
            // The whole image at once: one read of the result block is one result.
            Unit& u = units_[camera];
            mb::stampRead(u.image, protocol::monotonicMs(), u.result.capture_mono_ms,
                          callbacks_.clock_sync ? callbacks_.clock_sync() : protocol::ClockSync::Unknown);
            for (std::size_t i = 0; i < u.image.size(); ++i) {
                map->tab_input_registers[i] = u.image[i];
                map->tab_registers[i] = u.image[i];
            }
            for (std::size_t i = 0; i < u.control.size(); ++i)
                map->tab_registers[mb::kControlStart + i] = u.control[i];
        }
    }
    const int fd = modbus_get_socket(ctx);
    if (problem) {
        const std::uint8_t code = query[static_cast<std::size_t>(header)];
        // Codes 0x80-0xFF are exception responses, never requests: ILLEGAL FUNCTION under the
        // same code. libmodbus would answer with code + 0x80 wrapped to a byte, another function
        // (0xC5 -> 0x45); and it takes an exception reply's length from the function code, not
        // from the request's MBAP length. So the reply is made here (the MBAP header echoed).
        const std::array<std::uint8_t, 2> pdu{static_cast<std::uint8_t>(code | 0x80U),
                                              static_cast<std::uint8_t>(*problem)};
        return sendReply(fd, query, pdu);
    }
    const auto local = mb::localReply(query, options_.identity);
    if (local.exception) {
        {
            const std::lock_guard lock(mutex_);
            ++stats_.exceptions;
        }
        const std::array<std::uint8_t, 2> pdu{static_cast<std::uint8_t>(query[7] | 0x80U),
                                              static_cast<std::uint8_t>(*local.exception)};
        return sendReply(fd, query, pdu);
    }
    if (!local.pdu.empty()) return sendReply(fd, query, local.pdu);
    if (modbus_reply(ctx, query.data(), static_cast<int>(query.size()), map) == -1) return false;
    const std::uint8_t function = query[static_cast<std::size_t>(header)];
    if (function != 0x06 && function != 0x10) return true;
    const std::uint16_t address = be16(&query[static_cast<std::size_t>(header) + 1]);
    const std::uint16_t count = function == 0x06 ? 1 : be16(&query[static_cast<std::size_t>(header) + 3]);
    for (std::uint16_t k = 0; k < count; ++k) {
        const auto reg = static_cast<std::uint16_t>(address + k);
        const std::uint16_t value = map->tab_registers[reg];
        std::function<void()> call;
        {
            const std::lock_guard lock(mutex_);
            ++stats_.writes;
            const std::size_t slot = reg - mb::kControlStart;
            Unit& u = units_[camera];
            switch (reg) {
            case mb::kAcknowledge:
                u.control[slot] = value;
                if (value == (u.result.sequence & 0xFFFFU)) {
                    u.handshake_used = true;
                    u.flags.result_available = false;
                    u.flags.overrun = false;
                    u.refresh();
                    if (callbacks_.acknowledged) {
                        call = [cb = callbacks_.acknowledged, camera, s = u.result.sequence] { cb(camera, s); };
                    }
                }
                break;
            case mb::kLight:
                u.control[slot] = value;
                if (callbacks_.light) call = [cb = callbacks_.light, camera, on = value == 1] { cb(camera, on); };
                break;
            default: // 100 and 103: reserved, 0 only (checkControlValues), nothing to do
                break;
            }
        }
        if (call) call(); // outside the lock: a callback may call setFlags()
    }
    return true;
}

} // namespace fima::server
