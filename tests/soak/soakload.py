"""The soak's load on a real `fima serve`, as building blocks (tests/soak/run and the fault tests
in tests/e2e/faults_e2e.py use them).

- Server: `fima serve` on free ports with a temporary store; its log, RSS and open descriptors.
- Api: the HTTP API (docs/http-api.md) with a session: first-run setup (with the one-time setup code
  the server logs and writes beside its store: Server.setup_code, read_setup_code), login, GET, PUT.
- FimaClient: one real `fima client --json` process, every result line counted.
- SlowSubscriber: a stream subscriber in Python (docs/protocol.md) that reads a few results a
  second on a small receive buffer, so that its queue on the server overflows; it adds up the
  `dropped` counts the server tells it.
- ModbusPoller: python3-pymodbus polling the result block.
- WsViewer: the live view's WebSocket without a browser (also as a hostile client: from another
  address, with an Origin, its refusal's status kept); connect, cookie_header, set_cookies: the
  plain TCP connection and session cookies the clients share.
- Viewers: N pages of the web UI's live view in Debian's chromium (tests/soak/viewers.mjs,
  playwright-core), counting the frames each page drew.

Only the Python standard library and Debian's python3-pymodbus; run with /usr/bin/python3.
"""

import http.client
import json
import os
import re
import signal
import socket
import struct
import subprocess
import sys
import threading
import time
import zlib

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, "..", "data", "protocol"))
import make_golden as wire  # noqa: E402  (the protocol's second encoder: frame(), hello())

RESULT_REGISTERS = 97  # the whole result block of map versions 4 and 5 (docs/modbus.md)
PASSWORD = "soak-admin-pass"
SETUP_CODE = re.compile(r"setup code: ([A-Z2-9]{4}-[A-Z2-9]{4})")
SETUP_CODE_FILE = "setup-code"  # beside the store file while no account exists


def read_setup_code(log_path, db_path, timeout=5.0):
    """The first-start setup code (docs/http-api.md, "First start") of the server that logs to
    log_path with the store db_path: the log's line `setup code: XXXX-XXXX`, or the `setup-code`
    file beside the store. Waits up to `timeout` seconds (call it once the server listens: it writes
    the code as it starts listening); None when neither holds one by then (a server that asks for no
    code: the setup is then sent without one, and one that wants a code refuses that with 403)."""
    code_file = os.path.join(os.path.dirname(os.path.abspath(db_path)), SETUP_CODE_FILE)
    deadline = time.monotonic() + timeout
    while True:
        try:
            with open(log_path, errors="replace") as f:
                m = SETUP_CODE.search(f.read())
            if m:
                return m.group(1)
        except OSError:
            pass
        try:
            with open(code_file, errors="replace") as f:
                m = re.search(r"[A-Z2-9]{4}-[A-Z2-9]{4}", f.read())
            if m:
                return m.group(0)
        except OSError:
            pass
        if time.monotonic() > deadline:
            return None
        time.sleep(0.1)


def free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def connect(port, source=None, timeout=10.0, rcvbuf=None):
    """A TCP connection to 127.0.0.1:port from the loopback address `source` (e.g. 127.0.0.2 to play
    another host: Linux routes all of 127/8 to lo; None: the kernel's choice), `timeout` seconds on
    each operation, and a receive buffer of `rcvbuf` bytes (set before connecting, so that the
    window it announces is small)."""
    s = socket.socket()
    try:
        if rcvbuf:
            s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, rcvbuf)
        s.settimeout(timeout)
        if source:
            s.bind((source, 0))
        s.connect(("127.0.0.1", port))
    except OSError:
        s.close()
        raise
    return s


def cookie_header(cookies):
    """The value of a Cookie header sending `cookies` ({name: value})."""
    return "; ".join(f"{k}={v}" for k, v in cookies.items())


def set_cookies(headers):
    """The cookies ({name: value}) an answer's Set-Cookie headers set; `headers`: (name, value) pairs
    in order, as http.client's getheaders() gives them."""
    cookies = {}
    for k, v in headers:
        if k.lower() == "set-cookie":
            name, _, rest = v.partition("=")
            cookies[name.strip()] = rest.split(";", 1)[0]
    return cookies


def wait_until(condition, timeout, what, poll=0.1):
    """Waits for condition() to be true (its value is returned); AssertionError naming `what` after
    timeout seconds."""
    deadline = time.monotonic() + timeout
    while True:
        value = condition()
        if value:
            return value
        if time.monotonic() > deadline:
            raise AssertionError(f"{what}: not within {timeout} s")
        time.sleep(poll)


class Server:
    """`fima serve` on free ports, its output in serve.log of `folder`."""

    def __init__(self, fima, folder, *args, db=None, camera=None, log_name="serve.log"):
        self.fima = fima
        self.folder = folder
        self.db = db or os.path.join(folder, "fima.db")
        self.ports = {"modbus": free_port(), "stream": free_port(), "web": free_port()}
        self.log_path = os.path.join(folder, log_name)
        self.log = open(self.log_path, "w+")
        cmd = [fima, "serve", "--db", self.db, "--modbus-port", str(self.ports["modbus"]), "--stream-port",
               str(self.ports["stream"]), "--web-port", str(self.ports["web"]), *args]
        if camera:
            cmd += ["--camera", camera]
        self.started = time.monotonic()
        self.proc = subprocess.Popen(cmd, stdout=self.log, stderr=subprocess.STDOUT)

    @property
    def pid(self):
        return self.proc.pid

    def wait_ready(self, timeout=60.0):
        def listening():
            if self.proc.poll() is not None:
                raise AssertionError(f"fima serve exited early with {self.proc.returncode}:\n{self.log_text()}")
            for port in self.ports.values():
                try:
                    with socket.create_connection(("127.0.0.1", port), timeout=1):
                        pass
                except OSError:
                    return False
            return True

        wait_until(listening, timeout, "fima serve listens on its three ports")

    def setup_code(self, timeout=5.0):
        """This server's first-start setup code (read_setup_code), or None."""
        self.log.flush()
        return read_setup_code(self.log_path, self.db, timeout)

    def log_text(self):
        self.log.flush()
        with open(self.log_path, errors="replace") as f:
            return f.read()

    def rss_kb(self):
        with open(f"/proc/{self.pid}/status") as f:
            for line in f:
                if line.startswith("VmRSS:"):
                    return int(line.split()[1])
        raise AssertionError("no VmRSS")

    def fds(self):
        return len(os.listdir(f"/proc/{self.pid}/fd"))

    def fd_kinds(self):
        """The open descriptors by kind ("socket", "pipe", "anon_inode:[eventfd]", a file's path),
        as counts: what a descriptor count that moved was made of."""
        kinds = {}
        base = f"/proc/{self.pid}/fd"
        for fd in os.listdir(base):
            try:
                target = os.readlink(f"{base}/{fd}")
            except OSError:
                continue  # closed meanwhile
            kind = target.split(":[")[0] if target.startswith(("socket:", "pipe:")) else target
            kinds[kind] = kinds.get(kind, 0) + 1
        return kinds

    def stop(self, sig=signal.SIGTERM, timeout=30.0):
        """Sends sig; returns (exit code, seconds until it exited). Kills it after timeout."""
        t0 = time.monotonic()
        if self.proc.poll() is None:
            self.proc.send_signal(sig)
            try:
                self.proc.wait(timeout=timeout)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
                return None, time.monotonic() - t0
        return self.proc.returncode, time.monotonic() - t0

    def close(self):
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait()
        self.log.close()


def run_unittests(name, argv):
    """unittest's main on this module's tests with `argv` (a class or test name, unittest's options),
    verbose; the exit code: 1 when a test failed or none ran (a mistyped name must not pass)."""
    import unittest
    program = unittest.main(module="__main__", argv=[sys.argv[0], "-v", *argv], exit=False)
    if program.result.testsRun == 0:
        print(f"{name}: no test ran", file=sys.stderr)
        return 1
    return 0 if program.result.wasSuccessful() else 1


def problem_lines(log):
    """The log's warning and error lines (spdlog: `[...] [warning] ...`, `[error]`, `[critical]`), but
    the first start's announcement of the setup code (a warning by design: no account exists yet)."""
    return [line for line in log.splitlines()
            if ("[warning]" in line or "[error]" in line or "[critical]" in line) and not SETUP_CODE.search(line)]


class Api:
    """The HTTP API with one session (cookies and CSRF token)."""

    def __init__(self, port, timeout=20.0):
        self.port = port
        self.timeout = timeout
        self.cookies = {}
        self.csrf = None

    def request(self, method, path, body=None, headers=None):
        """(status, parsed JSON or raw bytes)."""
        c = http.client.HTTPConnection("127.0.0.1", self.port, timeout=self.timeout)
        try:
            h = dict(headers or {})
            data = None
            if body is not None:
                data = json.dumps(body).encode()
                h["Content-Type"] = "application/json"
            if self.cookies:
                h["Cookie"] = cookie_header(self.cookies)
            if self.csrf and method not in ("GET", "HEAD"):
                h["X-CSRF-Token"] = self.csrf
            c.request(method, path, body=data, headers=h)
            r = c.getresponse()
            raw = r.read()
            self.cookies.update(set_cookies(r.getheaders()))
            try:
                return r.status, json.loads(raw)
            except ValueError:
                return r.status, raw
        finally:
            c.close()

    def setup_admin(self, user="admin", password=PASSWORD, code=None):
        """Sets up the first admin, or logs in when the store has an account already. `code`: the
        server's first-start setup code, or a function giving it (e.g. Server.setup_code), called
        only when a setup is needed; None or a function's None: the setup is sent without one."""
        status, state = self.request("GET", "/api/auth/state")
        if status != 200 or not isinstance(state, dict):
            raise AssertionError(f"GET /api/auth/state: {status} {state}")
        status, body = 409, None
        if state.get("setup_required"):
            if callable(code):
                code = code()
            request = {"user": user, "password": password}
            if code is not None:
                request["code"] = code
            status, body = self.request("POST", "/api/auth/setup", request)
        if status == 409:  # set up already (or meanwhile, by another client)
            status, body = self.request("POST", "/api/auth/login", {"user": user, "password": password})
        if status not in (200, 201):
            hint = "" if code is not None or status != 403 else " (no setup code was found to send)"
            raise AssertionError(f"cannot set up or log in: {status} {body}{hint}")
        self.csrf = body["csrf_token"]
        return self

    def get(self, path):
        return self.request("GET", path)

    def put(self, path, body):
        return self.request("PUT", path, body)

    def post(self, path, body):
        return self.request("POST", path, body)


class Reader(threading.Thread):
    """A daemon thread running target() once."""

    def __init__(self, target, name):
        super().__init__(target=target, name=name, daemon=True)


class FimaClient:
    """One `fima client --json` process subscribed to every result; a thread reads its lines."""

    def __init__(self, fima, port, name, keep_sequences=False):
        self.name = name
        self.proc = subprocess.Popen([fima, "client", f"127.0.0.1:{port}", "--json", "--timeout", "30"],
                                     stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, bufsize=1)
        self.lock = threading.Lock()
        self.results = 0
        self.dropped = 0
        self.out_of_order = 0
        self.first = None
        self.last = None
        self.bad_lines = []
        self.sequences = [] if keep_sequences else None
        self.stderr = ""
        self.thread = Reader(self._read, f"client-{name}")
        self.thread.start()
        self.err_thread = Reader(self._read_err, f"client-{name}-err")
        self.err_thread.start()

    def _read(self):
        for line in self.proc.stdout:
            try:
                m = json.loads(line)
            except ValueError:
                with self.lock:
                    self.bad_lines.append(line.strip())
                continue
            if m.get("type") != "result":
                continue
            seq = m["sequence"]
            with self.lock:
                self.results += 1
                self.dropped += m["dropped"]
                if self.last is not None and seq <= self.last:
                    self.out_of_order += 1
                if self.first is None:
                    self.first = seq
                self.last = seq
                if self.sequences is not None:
                    self.sequences.append(seq)

    def _read_err(self):
        self.stderr = self.proc.stderr.read()

    def snapshot(self):
        with self.lock:
            return {"results": self.results, "dropped": self.dropped, "out_of_order": self.out_of_order,
                    "first": self.first, "last": self.last, "bad_lines": list(self.bad_lines[:3])}

    def wait_results(self, n, timeout):
        wait_until(lambda: self.snapshot()["results"] >= n, timeout, f"{self.name}: {n} results")

    def stop(self, timeout=15.0):
        if self.proc.poll() is None:
            self.proc.terminate()
        try:
            self.proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
        self.thread.join(timeout)
        self.err_thread.join(timeout)
        self.proc.stdout.close()
        self.proc.stderr.close()
        return self.proc.returncode


class StreamConnection:
    """A bare stream protocol connection (docs/protocol.md): frames out, frames in."""

    def __init__(self, port, rcvbuf=None, timeout=10.0):
        self.sock = connect(port, timeout=timeout, rcvbuf=rcvbuf)
        self.seq = 0

    def send(self, mtype, payload):
        self.sock.sendall(wire.frame(mtype, self.seq, payload))
        self.seq += 1

    def hello(self):
        self.send(wire.HELLO, wire.hello(1, 1, 0, 0, 0, "fima-soak"))

    def subscribe(self, groups=0x1F, min_interval_ms=0):
        self.send(wire.SUBSCRIBE, struct.pack("<II", min_interval_ms, groups))

    def heartbeat(self):
        self.send(wire.HEARTBEAT, struct.pack("<QQ", int(time.time() * 1000), 0))

    def _exact(self, n):
        buf = b""
        while len(buf) < n:
            chunk = self.sock.recv(n - len(buf))
            if not chunk:
                raise EOFError(f"closed after {len(buf)} of {n} bytes")
            buf += chunk
        return buf

    def receive(self):
        """(type, payload) of the next frame; checks its CRC."""
        header = self._exact(16)
        magic, _version, mtype, _flags, length, _seq = struct.unpack("<4sBBHII", header)
        if magic != b"FIMA":
            raise AssertionError(f"bad magic {magic!r}")
        rest = self._exact(length + 4)
        payload, crc = rest[:length], struct.unpack("<I", rest[length:])[0]
        if zlib.crc32(header + payload) != crc:
            raise AssertionError("bad CRC from the server")
        return mtype, payload

    def close(self):
        self.sock.close()


def error_message(payload):
    code, n = struct.unpack_from("<HH", payload)
    return code, payload[4:4 + n].decode("utf-8", "replace")


class SlowSubscriber:
    """Reads `rate` results a second through a small receive buffer: its queue on the server fills
    and the server drops its oldest results, telling it how many in each RESULT's `dropped`."""

    def __init__(self, port, rate=5.0, rcvbuf=2048):
        self.conn = StreamConnection(port, rcvbuf=rcvbuf)
        self.rate = rate
        self.lock = threading.Lock()
        self.results = 0
        self.dropped = 0  # the sum of what the server told it
        self.pairs = []  # (previous sequence, sequence, dropped) of each RESULT after the first
        self.last = None
        self.error = None
        self.stopping = threading.Event()
        self.conn.hello()
        mtype, payload = self.conn.receive()
        if mtype != wire.HELLO:
            raise AssertionError(f"slow subscriber: the server's first frame is type {mtype}")
        self.conn.subscribe()
        self.thread = Reader(self._run, "slow-subscriber")
        self.thread.start()

    def _run(self):
        last_hb = time.monotonic()
        try:
            while not self.stopping.is_set():
                mtype, payload = self.conn.receive()
                if mtype == wire.ERROR:
                    code, text = error_message(payload)
                    if code != 11:  # 11: shutting down, the end of every soak
                        self.error = f"ERROR {code}: {text}"
                    return
                if mtype == wire.RESULT:
                    seq, = struct.unpack_from("<I", payload, 0)
                    dropped, = struct.unpack_from("<I", payload, 20)
                    with self.lock:
                        self.results += 1
                        self.dropped += dropped
                        if self.last is not None:
                            self.pairs.append((self.last, seq, dropped))
                        self.last = seq
                now = time.monotonic()
                if now - last_hb > 3.0:  # the server's idle timeout is 15 s
                    self.conn.heartbeat()
                    last_hb = now
                time.sleep(1.0 / self.rate)
        except (OSError, EOFError, AssertionError) as e:
            if not self.stopping.is_set():
                self.error = f"{type(e).__name__}: {e}"

    def snapshot(self):
        with self.lock:
            return {"results": self.results, "dropped": self.dropped, "last": self.last, "error": self.error}

    def check_against(self, sequences):
        """How many RESULTs said a `dropped` count other than the results the reference client
        (which lost none) received between them; and the sum of those results."""
        emitted = sorted(sequences)
        import bisect
        mismatches, lost = 0, 0
        with self.lock:
            pairs = list(self.pairs)
        pairs = [p for p in pairs if p[0] >= emitted[0] and p[1] <= emitted[-1]]
        for prev, seq, dropped in pairs:
            between = bisect.bisect_left(emitted, seq) - bisect.bisect_right(emitted, prev)
            lost += between
            if between != dropped:
                mismatches += 1
        return mismatches, lost, len(pairs)

    def stop(self):
        self.stopping.set()
        self.thread.join(10)
        self.conn.close()


class ModbusPoller:
    """python3-pymodbus reading the whole result block every `period` seconds."""

    def __init__(self, port, name, period=0.05):
        from pymodbus.client import ModbusTcpClient
        self.client = ModbusTcpClient("127.0.0.1", port=port, timeout=5)
        self.name = name
        self.period = period
        self.lock = threading.Lock()
        self.reads = 0
        self.errors = []
        self.backwards = 0
        self.last = None
        self.stopping = threading.Event()
        if not self.client.connect():
            raise AssertionError(f"{name}: pymodbus cannot connect")
        self.thread = Reader(self._run, name)
        self.thread.start()

    def _run(self):
        while not self.stopping.is_set():
            try:
                rr = self.client.read_input_registers(0, RESULT_REGISTERS, slave=1)
            except Exception as e:  # pymodbus raises ConnectionException and others
                if not self.stopping.is_set():
                    with self.lock:
                        self.errors.append(f"{type(e).__name__}: {e}")
                return
            with self.lock:
                if rr.isError():
                    self.errors.append(str(rr))
                else:
                    regs = rr.registers
                    seq = (regs[2] << 16) | regs[3]
                    if self.last is not None and seq < self.last:
                        self.backwards += 1
                    self.last = seq
                    self.reads += 1
                if len(self.errors) > 20:
                    return
            self.stopping.wait(self.period)

    def snapshot(self):
        with self.lock:
            return {"reads": self.reads, "errors": list(self.errors[:3]), "n_errors": len(self.errors),
                    "backwards": self.backwards, "last": self.last}

    def stop(self):
        self.stopping.set()
        self.thread.join(10)
        self.client.close()


def find_chromium():
    for c in ("/usr/bin/chromium", "/usr/bin/chromium-browser"):
        if os.path.exists(c):
            return c
    return None


def ensure_playwright(node_dir):
    """node_dir holds package.json and package-lock.json of tests/e2e/web; `npm ci` there once."""
    if os.path.exists(os.path.join(node_dir, "node_modules", "playwright-core", "package.json")):
        return
    subprocess.run(["npm", "ci", "--prefix", node_dir, "--no-audit", "--no-fund"], check=True,
                   stdout=subprocess.DEVNULL, timeout=600)


class Viewers:
    """`count` pages of the live view in one headless chromium (tests/soak/viewers.mjs). It prints
    a JSON line of each page's frame count every second; `stop()` ends it."""

    def __init__(self, web_port, count, node_dir, chromium, password=PASSWORD):
        ensure_playwright(node_dir)
        self.proc = subprocess.Popen(
            ["node", os.path.join(HERE, "viewers.mjs"), "--base", f"http://127.0.0.1:{web_port}", "--count",
             str(count), "--user", "admin", "--password", password, "--chromium", chromium, "--modules",
             os.path.join(node_dir, "node_modules")],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, bufsize=1)
        self.lock = threading.Lock()
        self.frames = [0] * count
        self.ready = False
        self.errors = []
        self.stderr = ""
        self.thread = Reader(self._read, "viewers")
        self.thread.start()
        self.err_thread = Reader(self._read_err, "viewers-err")
        self.err_thread.start()

    def _read(self):
        for line in self.proc.stdout:
            try:
                m = json.loads(line)
            except ValueError:
                with self.lock:
                    self.errors.append(line.strip())
                continue
            with self.lock:
                if "frames" in m:
                    self.frames = m["frames"]
                    self.ready = self.ready or m.get("ready", False)
                if "error" in m:
                    self.errors.append(m["error"])

    def _read_err(self):
        self.stderr = self.proc.stderr.read()

    def snapshot(self):
        with self.lock:
            return {"frames": list(self.frames), "ready": self.ready, "errors": list(self.errors[:5])}

    def wait_ready(self, timeout):
        def up():
            if self.proc.poll() is not None:
                raise AssertionError(f"viewers.mjs exited with {self.proc.returncode}: {self.stderr}"
                                     f" {self.snapshot()['errors']}")
            s = self.snapshot()
            return s["ready"] and min(s["frames"]) > 0

        wait_until(up, timeout, "every live view page draws frames", poll=0.5)

    def stop(self):
        if self.proc.poll() is None:
            try:
                self.proc.stdin.close()  # viewers.mjs ends when its stdin closes
            except OSError:
                pass
            try:
                self.proc.wait(timeout=20)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        self.thread.join(10)
        self.err_thread.join(10)
        for f in (self.proc.stdin, self.proc.stdout, self.proc.stderr):
            f.close()
        return self.proc.returncode


class Load:
    """The soak's load: `subscribers` fima clients, a slow subscriber, `pollers` Modbus pollers and
    `viewers` browser pages on one server."""

    def __init__(self, fima, server, subscribers=16, pollers=8, viewers=4, slow=True, node_dir=None, chromium=None):
        self.clients = [FimaClient(fima, server.ports["stream"], f"sub{k + 1}", keep_sequences=(k == 0))
                        for k in range(subscribers)]
        self.slow = SlowSubscriber(server.ports["stream"]) if slow else None
        self.pollers = [ModbusPoller(server.ports["modbus"], f"poller{k + 1}") for k in range(pollers)]
        self.viewers = Viewers(server.ports["web"], viewers, node_dir, chromium) if viewers else None

    def wait_flowing(self, timeout):
        for c in self.clients:
            c.wait_results(10, timeout)
        for p in self.pollers:
            wait_until(lambda: p.snapshot()["reads"] >= 5, timeout, f"{p.name}: 5 reads")
        if self.slow:
            wait_until(lambda: self.slow.snapshot()["results"] >= 1, timeout, "the slow subscriber: a result")
        if self.viewers:
            self.viewers.wait_ready(timeout)

    def stop(self):
        for p in self.pollers:
            p.stop()
        if self.slow:
            self.slow.stop()
        if self.viewers:
            self.viewers.stop()
        for c in self.clients:
            c.stop()


class WsViewer:
    """A live view client without a browser: the WebSocket of GET /api/live with the session's
    cookie (RFC 6455: the client masks what it sends; the server's frames are not masked). With
    read=True a thread reads every message, acknowledges each frame and answers pings; with
    read=False it never reads.

    Options: `rcvbuf`, a small receive buffer; `source`, the loopback address to connect from;
    `origin`, an Origin header to send (none by default, like a non-browser client); `timeout` for
    the connection and the answer to the upgrade, `read_timeout` for each receive of the reading
    thread (None: `timeout`). `status` is the answer's HTTP status (None when none came within
    `timeout`) and `head` its head. An answer other than 101 raises AssertionError, unless
    refused_ok=True: then the status is kept for the caller to check (and nothing is read)."""

    def __init__(self, port, cookies, read=True, rcvbuf=None, timeout=10.0, source=None, origin=None,
                 refused_ok=False, read_timeout=None):
        import base64
        self.sock = connect(port, source, timeout, rcvbuf)
        key = base64.b64encode(os.urandom(16)).decode()
        lines = ["GET /api/live HTTP/1.1", f"Host: 127.0.0.1:{port}", "Upgrade: websocket", "Connection: Upgrade",
                 f"Sec-WebSocket-Key: {key}", "Sec-WebSocket-Version: 13"]
        if cookies:
            lines.append(f"Cookie: {cookie_header(cookies)}")
        if origin:
            lines.append(f"Origin: {origin}")
        self.sock.sendall(("\r\n".join(lines) + "\r\n\r\n").encode())
        head, ended = b"", None
        deadline = time.monotonic() + timeout
        while b"\r\n\r\n" not in head:
            if time.monotonic() >= deadline:
                ended = f"no whole answer within {timeout} s"
                break
            try:
                chunk = self.sock.recv(4096)
            except (socket.timeout, ConnectionResetError) as e:
                ended = type(e).__name__
                break
            if not chunk:
                ended = "closed by the server"
                break
            head += chunk
        m = re.match(rb"HTTP/1\.1 (\d{3})", head)
        self.status = int(m.group(1)) if m else None
        self.head, _, self.pending = head.partition(b"\r\n\r\n")
        upgraded = ended is None and self.status == 101
        if not upgraded and not refused_ok:
            self.sock.close()
            if ended:
                raise AssertionError(f"the WebSocket upgrade ended early ({ended}): {head[:200]!r}")
            raise AssertionError(f"no WebSocket upgrade: {self.head[:200]!r}")
        self.lock = threading.Lock()
        self.messages = 0
        self.error = None
        self.stopping = threading.Event()
        self.thread = None
        if read and upgraded:
            if read_timeout is not None:
                self.sock.settimeout(read_timeout)
            self.thread = Reader(self._run, "ws-viewer")
            self.thread.start()

    def _exact(self, n):
        while len(self.pending) < n:
            chunk = self.sock.recv(65536)
            if not chunk:
                raise EOFError("the server closed the WebSocket")
            self.pending += chunk
        out, self.pending = self.pending[:n], self.pending[n:]
        return out

    def _send(self, opcode, payload=b""):
        mask = os.urandom(4)
        masked = bytes(b ^ mask[i % 4] for i, b in enumerate(payload))
        self.sock.sendall(bytes([0x80 | opcode, 0x80 | len(payload)]) + mask + masked)

    def _run(self):
        try:
            while not self.stopping.is_set():
                b0, b1 = self._exact(2)
                n = b1 & 0x7F
                if n == 126:
                    n, = struct.unpack(">H", self._exact(2))
                elif n == 127:
                    n, = struct.unpack(">Q", self._exact(8))
                payload = self._exact(n)
                opcode = b0 & 0x0F
                if opcode == 0x9:
                    self._send(0xA, payload[:125])
                elif opcode == 0x8:
                    if not self.stopping.is_set():
                        self.error = "the server closed the WebSocket"
                    return
                elif b0 & 0x80 and opcode in (0x0, 0x2):
                    with self.lock:
                        self.messages += 1
                    self._send(0x1, b"ack")  # acknowledges the frame (docs/http-api.md), as the page does
        except (OSError, EOFError) as e:
            if not self.stopping.is_set():
                self.error = f"{type(e).__name__}: {e}"

    def snapshot(self):
        with self.lock:
            return {"messages": self.messages, "error": self.error}

    def wait_messages(self, n, timeout):
        wait_until(lambda: self.snapshot()["messages"] >= n or self.error, timeout, f"{n} live view messages")
        if self.error:
            raise AssertionError(f"live view: {self.error}")

    def stop(self):
        self.stopping.set()
        try:
            self.sock.shutdown(socket.SHUT_RDWR)
        except OSError:
            pass
        if self.thread:
            self.thread.join(10)
        self.sock.close()
