"""A client of the FiMa-Reader binary stream (docs/protocol.md), standard library only.

    import fima_client
    c = fima_client.connect("192.168.10.20", 5020)
    for r in c.results():
        if r.pose_valid:
            print(r.sequence, r.payload, r.pose.x_mm, r.timing.arrival_age_ms)

connect() does the TCP connect, the HELLO exchange and SUBSCRIBE; results() yields one Result per
RESULT frame (HEARTBEATs are handled inside: they are what keeps the connection alive both ways)
and raises one of the documented exceptions (FimaError and its subclasses) when the connection
ends, unless reconnect is on: then it connects again with back-off and goes on. The API has the
shape of the C++ library (client/stream_client.hpp): the same options, the same errors.

It speaks protocol versions 1 and 2. In version 2 a reader of several cameras names them (the
client's `cameras`), connect(cameras=[...]) chooses among them and each Result says its `camera`;
max_version=1 makes it a version 1 client (camera 1's results).

Thread-safety: a Client is used by one thread at a time.
"""

import collections
import random
import socket
import struct
import time
import zlib

__all__ = [
    "connect", "Client", "Result", "Heartbeat", "Hello", "Pose", "Docking", "Validity", "Timing",
    "Counters", "FimaError", "ConnectError", "ReceiveTimeout", "ConnectionClosed", "ServerError",
    "ProtocolError", "ALL_GROUPS", "GROUP_IDENTITY", "GROUP_POSE", "GROUP_DOCKING", "GROUP_QUALITY",
    "GROUP_COUNTERS", "GROUP_VALIDITY", "GROUP_TIMING", "DEFAULT_PORT", "PROTOCOL_VERSION",
    "MIN_PROTOCOL_VERSION", "MAX_CAMERAS",
]

MIN_PROTOCOL_VERSION, PROTOCOL_VERSION = 1, 2  # the versions this library speaks; the newest
MAX_CAMERAS = 32  # version 2: cameras are numbered 1 to at most 32 (a reader runs up to 4)
MAX_CAMERA_NAME = 32  # bytes (1-32)
MAX_HELLO_NAME = 64
DEFAULT_PORT = 5020
MAGIC = b"FIMA"
MAX_PAYLOAD = 65536
HELLO, SUBSCRIBE, RESULT, HEARTBEAT, ERROR = 1, 2, 3, 4, 5

GROUP_IDENTITY, GROUP_POSE, GROUP_DOCKING, GROUP_QUALITY = 0x01, 0x02, 0x04, 0x08
GROUP_COUNTERS, GROUP_VALIDITY, GROUP_TIMING = 0x10, 0x20, 0x40
ALL_GROUPS = 0x7F

STATE_READY, STATE_FAULT, STATE_FINISHED, STATE_IMAGE_DEGRADED = 0x1, 0x2, 0x4, 0x8
CLOCK_NAMES = {0: "unknown", 1: "synchronised", 2: "not_synchronised"}
AGE_UNKNOWN = 0xFFFFFFFF
READ_BY = {0: "none", 1: "data_matrix", 2: "data_matrix_box", 3: "ids_registry", 4: "tracked",
           5: "joint_data_matrix", 6: "registry_symbol"}
POSE_STATUS = {0: "valid", 1: "too_few_points", 2: "degenerate", 3: "behind_camera", 4: "high_error",
               5: "not_converged", 6: "uncertain", 7: "few_corners", 8: "ambiguous", 9: "track_disagrees",
               255: "none"}
ERROR_NAMES = {1: "malformed frame", 2: "bad CRC", 3: "frame too large", 4: "unknown message type",
               5: "unsupported version", 6: "unexpected message", 7: "sequence error", 8: "invalid request",
               9: "timeout", 10: "too many connections", 11: "shutting down"}


class FimaError(Exception):
    """Every error of this library."""


class ConnectError(FimaError):
    """The name did not resolve, or the TCP connection was refused or unreachable."""


class ReceiveTimeout(FimaError):
    """The server sent nothing within the timeout (its heartbeats stopped: a dead peer)."""


class ConnectionClosed(FimaError):
    """The connection ended: the server closed it, or the network lost it."""


class ServerError(FimaError):
    """The server sent ERROR: `code` is its error code (docs/protocol.md §6), `message` its text."""

    def __init__(self, code, message):
        super().__init__(f"{ERROR_NAMES.get(code, code)}: {message}")
        self.code = code
        self.message = message


class ProtocolError(FimaError):
    """The server sent something this client cannot accept, or cannot serve what it was asked for
    (code 8: a camera it does not run in this session); it was told with ERROR `code`."""

    def __init__(self, code, message):
        super().__init__(message)
        self.code = code


Pose = collections.namedtuple("Pose", "x_mm y_mm z_mm roll_deg pitch_deg yaw_deg")
Docking = collections.namedtuple("Docking", "x_mm y_mm theta_deg")
Validity = collections.namedtuple(
    "Validity", "pose_status corners sd_mm sd_deg docking_sd image_white image_noise")
Counters = collections.namedtuple(
    "Counters", "reads no_reads dropped_frames uptime_s fps latency_ms_p50 latency_ms_p99 skipped_frames")


class Timing(collections.namedtuple("Timing", "reader_state clock age_ms sent_mono_ms arrival_age_ms")):
    """The timing group: the reader's state bits, its clock ("synchronised", ...), the age when sent
    (None: unknown), the send time on the reader's monotonic clock, and the age on arrival as this
    client estimates it (None without an age). docs/protocol.md §4.6."""

    @property
    def ready(self):
        return bool(self.reader_state & STATE_READY)

    @property
    def fault(self):
        return bool(self.reader_state & STATE_FAULT)


class Result:
    """One RESULT. Groups not asked for (or not sent) are None: pose, docking, validity, timing,
    counters; quality's rms_px and latency_ms likewise. `camera` is the camera it is of (1 in a
    version 1 session), `camera_name` its name (None in a version 1 session); `sequence` counts
    that camera's results."""

    __slots__ = ("sequence", "capture_time_ms", "frame_number", "pattern_seen", "pose_valid", "docking_valid",
                 "pose_ambiguous", "read_by", "groups", "dropped", "skipped", "submarker_mask", "id_top_right",
                 "id_bottom_left", "payload", "pose", "docking", "rms_px", "latency_ms", "counters", "validity",
                 "timing", "camera", "camera_name")

    def __init__(self):
        for name in self.__slots__:
            setattr(self, name, None)

    def __repr__(self):
        return (f"Result(camera={self.camera}, sequence={self.sequence}, payload={self.payload!r}, "
                f"pose_valid={self.pose_valid}, pose={self.pose}, docking={self.docking})")


class Heartbeat(collections.namedtuple("Heartbeat",
                                       "time_ms dropped_total reader_state clock sent_mono_ms camera_states")):
    """One HEARTBEAT. reader_state, clock and sent_mono_ms are None when the server did not send
    them; camera_states (version 2) is each camera's reader state, camera 1 first: camera k's is
    camera_states[k - 1] (empty when absent; reader_state is camera 1's)."""

    __slots__ = ()

    def __new__(cls, time_ms, dropped_total, reader_state=None, clock=None, sent_mono_ms=None, camera_states=None):
        return super().__new__(cls, time_ms, dropped_total, reader_state, clock, sent_mono_ms,
                               [] if camera_states is None else list(camera_states))


Hello = collections.namedtuple(
    "Hello", "min_version max_version capabilities idle_timeout_ms heartbeat_interval_ms name cameras")


class _Reader:
    """Little-endian fields from a payload; IndexError-free: short() says the payload ran out."""

    def __init__(self, data):
        self.data, self.at = data, 0

    def take(self, fmt):
        size = struct.calcsize(fmt)
        if self.at + size > len(self.data):
            raise ValueError("payload shorter than its fields")
        values = struct.unpack_from(fmt, self.data, self.at)
        self.at += size
        return values

    def text(self, n, limit):
        if n > limit or self.at + n > len(self.data):
            raise ValueError("a string longer than its frame or its limit")
        raw = self.data[self.at:self.at + n]
        self.at += n
        return raw.decode("utf-8")  # UnicodeDecodeError is a ValueError

    def camera_name(self):
        """A str8 of 1-32 bytes (version 2's camera names)."""
        n = self.take("<B")[0]
        if n == 0:
            raise ValueError("an empty camera name")
        return self.text(n, MAX_CAMERA_NAME)

    def remaining(self):
        return len(self.data) - self.at


def _finite(values):
    return all(v == v and v not in (float("inf"), float("-inf")) for v in values)


def decode_hello(payload, version=1, server=True):
    """A HELLO payload to a Hello (ValueError: malformed, docs/protocol.md §4.1). `version` is the
    frame's (the session's); from version 2 a server's HELLO carries the camera list after the name
    (`cameras`, a list of names, camera 1 first; None otherwise). Bytes after the fields of the
    version are a newer version's: ignored (so a client's HELLO is read up to its name)."""
    rd = _Reader(payload)
    lo, hi, caps, idle, heartbeat, n = rd.take("<BBIIIB")
    if lo == 0 or lo > hi:
        raise ValueError(f"version range {lo}-{hi}")
    name = rd.text(n, MAX_HELLO_NAME)
    cameras = None
    if server and version >= 2:
        if rd.remaining() == 0:
            raise ValueError("a version 2 server's HELLO without its camera list")
        count = rd.take("<B")[0]
        if not 1 <= count <= MAX_CAMERAS:
            raise ValueError(f"{count} cameras (1 to {MAX_CAMERAS})")
        cameras = [rd.camera_name() for _ in range(count)]
    return Hello(lo, hi, caps, idle, heartbeat, name, cameras)


def decode_result(payload, version=1):
    """A RESULT payload to a Result (ValueError: malformed, as docs/protocol.md §4.3 says), read as
    a frame of `version` (the session's): from version 2 the counters group is always 44 bytes and
    the camera fields follow the groups."""
    rd = _Reader(payload)
    r = Result()
    (r.sequence, r.capture_time_ms, r.frame_number, flags, read_by, r.groups, r.dropped,
     r.skipped) = rd.take("<IQIHBBII")
    r.pattern_seen, r.pose_valid = bool(flags & 1), bool(flags & 2)
    r.docking_valid, r.pose_ambiguous = bool(flags & 4), bool(flags & 8)
    r.read_by = READ_BY.get(read_by, "unknown")
    g = r.groups
    if g & GROUP_IDENTITY:
        r.submarker_mask, r.id_top_right, r.id_bottom_left, n = rd.take("<BiiH")
        if r.submarker_mask > 0x0F or r.id_top_right < -1 or r.id_bottom_left < -1:
            raise ValueError("identity group out of range")
        r.payload = rd.text(n, 1024)
    if g & GROUP_POSE:
        values = rd.take("<6d")
        if not _finite(values):
            raise ValueError("pose not finite")
        r.pose = Pose(*values) if r.pose_valid else None
    if g & GROUP_DOCKING:
        values = rd.take("<3d")
        if not _finite(values):
            raise ValueError("docking not finite")
        r.docking = Docking(*values) if r.docking_valid else None
    if g & GROUP_QUALITY:
        r.rms_px, r.latency_ms = rd.take("<2d")
    if g & GROUP_COUNTERS:
        reads, no_reads, dropped, uptime, fps, p50, p99 = rd.take("<IIIIddd")
        if version >= 2:  # always whole: the camera fields come after it
            skipped = rd.take("<I")[0]
        else:
            skipped = rd.take("<I")[0] if rd.remaining() > 0 else 0  # appended later: a 40-byte group reads 0
        r.counters = Counters(reads, no_reads, dropped, uptime, fps, p50, p99, skipped)
    if g & GROUP_VALIDITY:
        status, corners, *v = rd.take("<BB11d")
        if not _finite(v) or min(v) < 0:
            raise ValueError("validity value not finite or negative")
        r.validity = Validity(POSE_STATUS.get(status, "unknown"), corners, tuple(v[0:3]), tuple(v[3:6]),
                              tuple(v[6:9]), v[9], v[10])
    if g & GROUP_TIMING:
        state, clock, age, sent = rd.take("<HBIQ")
        r.timing = Timing(state, CLOCK_NAMES.get(clock, "unknown"), None if age == AGE_UNKNOWN else age, sent, None)
    if version >= 2:  # after the groups this version knows: the camera (0 is invalid)
        r.camera = rd.take("<B")[0]
        if not 1 <= r.camera <= MAX_CAMERAS:
            raise ValueError(f"camera {r.camera} (1 to {MAX_CAMERAS})")
        r.camera_name = rd.camera_name()
    else:
        r.camera = 1  # a version 1 session is camera 1's
    return r  # bits above the groups known: a later version's, their bytes ignored


def decode_heartbeat(payload, version=1):
    """A HEARTBEAT payload to a Heartbeat (ValueError: malformed), read as a frame of `version`:
    from version 2 the camera states may follow sent_mono_ms."""
    rd = _Reader(payload)
    time_ms, dropped_total = rd.take("<QQ")
    state = clock = sent = None
    states = []
    if rd.remaining() >= 2:
        state = rd.take("<H")[0]
        if rd.remaining() >= 9:
            c, sent = rd.take("<BQ")
            clock = CLOCK_NAMES.get(c, "unknown")
            if version >= 2 and rd.remaining() > 0:
                count = rd.take("<B")[0]
                if not 1 <= count <= MAX_CAMERAS:
                    raise ValueError(f"{count} camera states (1 to {MAX_CAMERAS})")
                states = list(rd.take(f"<{count}H"))
    return Heartbeat(time_ms, dropped_total, state, clock, sent, states)


class _ArrivalDelay:
    """The wait beyond the session's quickest frame (docs/protocol.md §4.6; protocol/arrival_age.hpp)."""

    DRIFT = 1e-4

    def __init__(self):
        self.min_offset = None
        self.last = 0.0

    def observe(self, sent_mono_ms, arrival_ms):
        offset = arrival_ms - sent_mono_ms
        if self.min_offset is None:
            self.min_offset = offset
        else:
            self.min_offset = min(self.min_offset + self.DRIFT * max(0.0, arrival_ms - self.last), offset)
        self.last = arrival_ms
        return offset - self.min_offset


def _frame(msg_type, sequence, payload, version=MIN_PROTOCOL_VERSION):
    head = MAGIC + struct.pack("<BBHII", version, msg_type, 0, len(payload), sequence)
    body = head + payload
    return body + struct.pack("<I", zlib.crc32(body) & 0xFFFFFFFF)


class Client:
    """A session with the reader. Use connect() to make one. Once connected, `version` is the
    agreed protocol version and `cameras` the reader's camera names, camera 1 first (version 2;
    None in a version 1 session)."""

    def __init__(self, host, port=DEFAULT_PORT, *, min_interval_ms=0, groups=ALL_GROUPS, timeout=5.0,
                 max_age_ms=0, name="fima-python-client", receive_buffer=8192, reconnect=False,
                 reconnect_max_delay=5.0, cameras=None, max_version=PROTOCOL_VERSION):
        if not 0 <= min_interval_ms <= 3_600_000:
            raise ValueError("min_interval_ms must be 0-3600000")
        if timeout <= 0:
            raise ValueError("timeout must be above 0 s")
        if max_version not in range(MIN_PROTOCOL_VERSION, PROTOCOL_VERSION + 1):
            raise ValueError(f"max_version must be {MIN_PROTOCOL_VERSION}-{PROTOCOL_VERSION}")
        if cameras is not None:
            wanted = list(cameras)
            if not wanted or not all(type(k) is int and 1 <= k <= MAX_CAMERAS for k in wanted):
                raise ValueError(f"cameras must be camera numbers 1-{MAX_CAMERAS} (None: every camera)")
            cameras = tuple(sorted(set(wanted)))
            if max_version < 2 and cameras != (1,):
                raise ValueError("a version 1 session serves camera 1 only")
        self.host, self.port = host, port
        self.min_interval_ms, self.groups = min_interval_ms, groups
        self.timeout, self.max_age_ms, self.name = timeout, max_age_ms, name
        self.receive_buffer, self.reconnect = receive_buffer, reconnect
        self.reconnect_max_delay = reconnect_max_delay
        self.subscribed_cameras, self.max_version = cameras, max_version
        self.server_hello = None
        self.version = self.cameras = None  # the session's, from the server's HELLO
        self.results_received = self.dropped_total = self.stale_dropped = self.reconnects = 0
        self._sock = None

    # -- session ---------------------------------------------------------------------------
    def open(self):
        """Connects, exchanges HELLOs and subscribes (ConnectError, ReceiveTimeout, ServerError...)."""
        self.close()
        self.version = self.cameras = None  # until the server's HELLO
        self._sock = self._connect()
        self._buffer = bytearray()
        self._send_seq = self._recv_seq = 0
        self._heartbeat_every = None  # until the server's HELLO says its idle timeout
        self._delay = _ArrivalDelay()
        idle_ms = int(self.timeout * 1000)
        name = self.name.encode("utf-8")[:MAX_HELLO_NAME]
        # The header carries this client's newest version, the payload its range (docs/protocol.md §5).
        self._send(HELLO, struct.pack("<BBIII", MIN_PROTOCOL_VERSION, self.max_version, 0, idle_ms, 0)
                   + bytes([len(name)]) + name, version=self.max_version)
        msg_type, version, payload = self._read_frame(time.monotonic() + self.timeout)
        if msg_type == ERROR:
            raise self._server_error(payload, closing=True)
        if msg_type != HELLO:
            self._protocol_error(6, f"expected HELLO, got type {msg_type}")
        try:
            hello = decode_hello(payload)  # the fields of every version, to agree on one
        except ValueError as e:
            self._protocol_error(1, f"HELLO: {e}")
        agreed = min(self.max_version, hello.max_version)
        if agreed < max(MIN_PROTOCOL_VERSION, hello.min_version) or version != agreed:
            self._protocol_error(5, f"the server chose version {version} of its {hello.min_version}-"
                                    f"{hello.max_version}, this client speaks "
                                    f"{MIN_PROTOCOL_VERSION}-{self.max_version}")
        if agreed >= 2:
            try:
                hello = decode_hello(payload, agreed)  # with the camera list
            except ValueError as e:
                self._protocol_error(1, f"HELLO: {e}")
        self.version, self.cameras = agreed, hello.cameras
        self.server_hello = {"capabilities": hello.capabilities, "idle_timeout_ms": hello.idle_timeout_ms,
                             "heartbeat_interval_ms": hello.heartbeat_interval_ms, "name": hello.name,
                             "min_version": hello.min_version, "max_version": hello.max_version,
                             "cameras": None if hello.cameras is None else list(hello.cameras)}
        self._heartbeat_every = hello.idle_timeout_ms / 3000.0 if hello.idle_timeout_ms else None
        subscribe = struct.pack("<II", self.min_interval_ms, self.groups)
        if self.subscribed_cameras is not None:
            # A version 1 session serves camera 1 only (and does not know the field); version 2 the
            # HELLO's. A camera beyond them is refused here, as a version 2 server would (ERROR 8).
            served = len(self.cameras) if self.version >= 2 else 1
            beyond = [k for k in self.subscribed_cameras if k > served]
            if beyond:
                self._protocol_error(8, f"camera {beyond[0]} asked for, this version {self.version} session "
                                        f"serves {served} camera{'s' if served > 1 else ''}")
            if self.version >= 2:
                subscribe += struct.pack("<I", sum(1 << (k - 1) for k in self.subscribed_cameras))
        self._send(SUBSCRIBE, subscribe)
        return self

    def _connect(self):
        # The receive buffer is set before connect: the window the SYN advertises follows it, and
        # a window once advertised is never taken back (set after, up to 64 KiB come in anyway).
        where = f"{self.host}:{self.port}"
        try:
            addresses = socket.getaddrinfo(self.host, self.port, type=socket.SOCK_STREAM)
        except OSError as e:
            raise ConnectError(f"cannot resolve {self.host}: {e.strerror or e}") from e
        last = None
        for family, kind, proto, _, address in addresses:
            s = socket.socket(family, kind, proto)
            try:
                if self.receive_buffer:
                    s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, self.receive_buffer)
                s.settimeout(self.timeout)
                s.connect(address)
                s.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
                return s
            except socket.timeout as e:
                s.close()
                last = ReceiveTimeout(f"cannot connect to {where}: timed out")
                last.__cause__ = e
            except OSError as e:
                s.close()
                last = ConnectError(f"cannot connect to {where}: {e.strerror or e}")
                last.__cause__ = e
        raise last or ConnectError(f"cannot connect to {where}: no address")

    def close(self):
        if self._sock is not None:
            try:
                self._sock.close()
            finally:
                self._sock = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    # -- receiving -------------------------------------------------------------------------
    def receive(self):
        """The next Result or Heartbeat; raises when the connection ends (no reconnect here)."""
        if self._sock is None:
            raise FimaError("receive before connect")
        deadline = time.monotonic() + self.timeout
        stale_before = self.stale_dropped
        while True:
            try:
                msg_type, version, payload = self._read_frame(deadline)
            except ReceiveTimeout as e:
                if self.stale_dropped > stale_before:  # frames came, but none max_age lets through
                    raise ReceiveTimeout(f"no result younger than max_age within the timeout "
                                         f"({self.stale_dropped - stale_before} older or of unknown age dropped)") from e
                raise
            if version != self.version:
                self._protocol_error(5, f"frame of version {version} in a version {self.version} session")
            if msg_type == RESULT:
                try:
                    r = decode_result(payload, self.version)
                    if self.cameras is not None and r.camera > len(self.cameras):
                        raise ValueError(f"camera {r.camera} of a reader of {len(self.cameras)}")
                except (ValueError, struct.error) as e:
                    self._protocol_error(1, f"RESULT: {e}")
                self.results_received += 1
                self.dropped_total += r.dropped
                if r.timing is not None:
                    extra = self._delay.observe(r.timing.sent_mono_ms, time.monotonic() * 1000.0)
                    if r.timing.age_ms is not None:
                        r.timing = r.timing._replace(arrival_age_ms=r.timing.age_ms + extra)
                # With max_age_ms, a result whose age cannot be told (no timing group, or the reader
                # does not know it) is not returned either: an unknown age is not a fresh one.
                if self.max_age_ms and (r.timing is None or r.timing.arrival_age_ms is None
                                        or r.timing.arrival_age_ms > self.max_age_ms):
                    self.stale_dropped += 1
                    continue
                return r
            if msg_type == HEARTBEAT:
                try:
                    h = decode_heartbeat(payload, self.version)
                    if h.camera_states and self.cameras is not None and len(h.camera_states) != len(self.cameras):
                        raise ValueError(f"{len(h.camera_states)} camera states from a reader of {len(self.cameras)}")
                except ValueError as e:
                    self._protocol_error(1, f"HEARTBEAT: {e}")
                if h.sent_mono_ms is not None:
                    self._delay.observe(h.sent_mono_ms, time.monotonic() * 1000.0)
                return h
            if msg_type == ERROR:
                raise self._server_error(payload, closing=True)
            if msg_type >= 0x80:
                continue  # a newer server's extension: skipped
            self._protocol_error(6, f"message type {msg_type} is not sent by a server after HELLO")

    def results(self):
        """Yields every Result. With reconnect, a lost connection (closed, timed out, the server
        shutting down or refusing) is opened again after 0.2 s, doubling to reconnect_max_delay
        (with 20% jitter), for ever; `reconnects` counts them. Without, the error is raised."""
        delay = 0.2
        while True:
            try:
                if self._sock is None:
                    self.open()
                    delay = 0.2
                while True:
                    item = self.receive()
                    if isinstance(item, Result):
                        yield item
            except (ConnectError, ReceiveTimeout, ConnectionClosed, ServerError, ProtocolError):
                self.close()
                if not self.reconnect:
                    raise
            self.reconnects += 1
            time.sleep(delay * random.uniform(0.8, 1.2))
            delay = min(delay * 2, self.reconnect_max_delay)

    # -- frames ----------------------------------------------------------------------------
    def _send(self, msg_type, payload, version=None):
        try:
            self._sock.sendall(_frame(msg_type, self._send_seq, payload, version or self._wire_version()))
        except OSError as e:
            self.close()
            raise ConnectionClosed(f"connection lost while sending: {e}") from e
        self._send_seq = (self._send_seq + 1) & 0xFFFFFFFF
        self._last_sent = time.monotonic()

    def _read_frame(self, deadline):
        while True:
            frame = self._take_frame()
            if frame is not None:
                return frame
            now = time.monotonic()
            if now >= deadline:
                self.close()
                raise ReceiveTimeout("no frame from the server within the timeout")
            wait = deadline - now
            if self._heartbeat_every:
                due = self._last_sent + self._heartbeat_every
                if now >= due:
                    self._send(HEARTBEAT, struct.pack("<QQ", int(time.time() * 1000), 0))
                    continue
                wait = min(wait, due - now)
            self._sock.settimeout(max(wait, 0.001))
            try:
                chunk = self._sock.recv(65536)
            except socket.timeout:
                continue
            except OSError as e:
                self.close()
                raise ConnectionClosed(f"connection lost: {e}") from e
            if not chunk:
                cut = len(self._buffer) > 0
                self.close()
                raise ConnectionClosed("the server closed the connection" +
                                       (" in the middle of a frame" if cut else ""))
            self._buffer += chunk

    def _wire_version(self):
        """The version of this client's frames: the session's, or 1 (every server reads it) before
        the versions are agreed."""
        return self.version or MIN_PROTOCOL_VERSION

    def _take_frame(self):
        b = self._buffer
        for i in range(min(len(b), 4)):  # refuse garbage at its first wrong byte
            if b[i] != MAGIC[i]:
                self._protocol_error(1, "bad magic (not a FIMA frame)")
        if len(b) < 16:
            return None
        version, msg_type, flags, length, sequence = struct.unpack_from("<BBHII", b, 4)
        if length > MAX_PAYLOAD:
            self._protocol_error(3, f"frame of {length} bytes")
        if len(b) < 20 + length:
            return None
        crc = struct.unpack_from("<I", b, 16 + length)[0]
        if zlib.crc32(bytes(b[:16 + length])) & 0xFFFFFFFF != crc:
            self._protocol_error(2, "bad CRC")
        if version == 0 or flags != 0:
            self._protocol_error(1, "version 0 or flags set")
        if msg_type == 0 or 0x06 <= msg_type < 0x80:
            self._protocol_error(4, f"unknown message type {msg_type}")
        if sequence != self._recv_seq:
            self._protocol_error(7, f"frame sequence {sequence}, expected {self._recv_seq}")
        self._recv_seq = (self._recv_seq + 1) & 0xFFFFFFFF
        payload = bytes(b[16:16 + length])
        del b[:20 + length]
        return msg_type, version, payload

    def _server_error(self, payload, closing):
        try:
            code, n = struct.unpack_from("<HH", payload)
            text = payload[4:4 + n].decode("utf-8", "replace")
        except struct.error:
            code, text = 1, "a malformed ERROR"
        if closing:
            self.close()
        return ServerError(code, text)

    def _protocol_error(self, code, message):
        if self._sock is not None:
            try:
                text = message.encode("utf-8")[:1024]
                self._sock.settimeout(0.5)
                self._sock.sendall(_frame(ERROR, self._send_seq, struct.pack("<HH", code, len(text)) + text,
                                          self._wire_version()))
            except OSError:
                pass
        self.close()
        raise ProtocolError(code, f"protocol error: {message}")


def connect(host, port=DEFAULT_PORT, **options):
    """A Client connected and subscribed: see Client for the options (min_interval_ms, groups,
    timeout, max_age_ms, name, receive_buffer, reconnect, reconnect_max_delay, cameras: the camera
    numbers 1-32 to subscribe to, None for every camera; max_version: 2, or 1 for a version 1
    client). With reconnect, a first connection that fails is retried by results() instead of
    raising here."""
    c = Client(host, port, **options)
    try:
        c.open()
    except FimaError:
        if not options.get("reconnect"):
            raise
    return c
