#!/usr/bin/python3
"""Hostile clients against the real `fima serve` (issue 19; docs/security.md, docs/http-api.md).

Each numbered defect of the issue is a test method named after it (test_01_... to test_12_...),
asserting the fixed behaviour; the classes share one server each (a served replay, `fima simulate`'s
approach in a loop) and most keep a witness on the other ports: a pymodbus read answered and a
`fima client` receiving RESULTs while the web port is attacked.

- JsonBodies (1, 2): JSON nested 100 000, 1 000 and 65 deep refused with a clear 400 (depth limit
  64); uploads over 1 MiB within a route's limit pass the HTTP layer (no 413).
- UnauthenticatedBodies (3): a 16 MiB body to an admin route without a session is answered 401
  before it is sent; 12 of them at once leave the server's resident memory alone.
- Logins (4, 9, 10): the failed-login back-off blocks the attacker's address, not the admin; an
  unknown user and a wrong password take the same time; 300 refused logins add few events; hostile
  user names forge no log line.
- HttpConnections (5, 11): 80 half-open connections from one address (slowloris): others are served,
  at most 16 admitted, closed at the 5 s header deadline; request smuggling (odd
  Transfer-Encoding), a missing or doubled Host: one 400 and the connection closed.
- FirstStart (6): DNS rebinding (a foreign Host) refused; the first-start setup needs the one-time
  code the server logs and writes beside its store.
- LiveView (7): the live view's WebSocket refuses a foreign Origin and a fifth viewer of a session;
  many viewers never lock an AMR out of the stream port.
- Admission (8): silent connections from one address on the stream and Modbus ports do not lock a
  real client from another out.
- Audit (12): calibration and marker changes through the API leave an event naming the user.

The clients bind to other loopback addresses (127.0.0.2 and up) to play the attacker (Linux routes
all of 127/8 to lo). Every wait is bounded.
Usage: hostile_e2e.py --fima PATH [unittest arguments, e.g. a test class name]
"""

import argparse
import http.client
import json
import os
import re
import selectors
import socket
import statistics
import struct
import subprocess
import sys
import tempfile
import threading
import time
import unittest
import zlib

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "soak"))
import soakload as sl  # noqa: E402

FIMA = None  # set in main()
LIMIT = 60.0  # seconds for a server to start or a condition to come true
ATTACKER = "127.0.0.2"  # the hostile clients' source address
MIB = 1024 * 1024

_replay = {}  # setUpModule: {"tmp", "dir", "calibration"}


def setUpModule():  # noqa: N802 (unittest's name)
    tmp = tempfile.TemporaryDirectory(prefix="fima-hostile-replay-")
    folder = os.path.join(tmp.name, "replay")
    out = subprocess.run([FIMA, "simulate", "--out-dir", folder, "--frames", "12"], capture_output=True, text=True,
                         timeout=LIMIT)
    if out.returncode != 0:
        tmp.cleanup()
        raise AssertionError(f"fima simulate: {out.returncode}\n{out.stdout}{out.stderr}")
    with open(os.path.join(folder, "calibration.json")) as f:
        _replay.update(tmp=tmp, dir=folder, calibration=json.load(f))


def tearDownModule():  # noqa: N802
    if "tmp" in _replay:
        _replay["tmp"].cleanup()


# ---- HTTP, as bytes and as a client ------------------------------------------------------------


class Answer:
    """One HTTP answer: status, headers (lower-case names; the first of each), body bytes, and the
    cookies it sets."""

    def __init__(self, status, headers, body, cookies=None):
        self.status, self.headers, self.body = status, headers, body
        self.cookies = cookies or {}

    def json(self):
        try:
            return json.loads(self.body)
        except ValueError:
            return None

    def error(self):
        j = self.json()
        return j.get("error", "") if isinstance(j, dict) else self.body[:300].decode("utf-8", "replace")

    def __repr__(self):
        return f"{self.status} {self.body[:300]!r}"


def request(port, method, path, body=None, headers=None, source="127.0.0.1", timeout=20.0):
    """One request on its own connection from `source`; an Answer. `body`: bytes, str or None. A
    server that answers and closes before the whole body is sent is read all the same."""
    c = http.client.HTTPConnection("127.0.0.1", port, timeout=timeout, source_address=(source, 0))
    try:
        if isinstance(body, str):
            body = body.encode()
        try:
            c.request(method, path, body=body, headers=dict(headers or {}))
        except (BrokenPipeError, ConnectionResetError) as e:
            try:
                r = c.getresponse()  # what it said before it stopped reading
            except (OSError, http.client.HTTPException):
                raise e from None
        else:
            r = c.getresponse()
        return Answer(r.status, {k.lower(): v for k, v in reversed(r.getheaders())}, r.read(),
                      sl.set_cookies(r.getheaders()))
    finally:
        c.close()


def login(port, user, password, source="127.0.0.1", timeout=20.0):
    return request(port, "POST", "/api/auth/login", json.dumps({"user": user, "password": password}),
                   {"Content-Type": "application/json"}, source=source, timeout=timeout)


def login_cookies(port, user, password, source):
    """The session cookies of a login from `source`."""
    a = login(port, user, password, source=source)
    if a.status != 200:
        raise AssertionError(f"login as {user} from {source}: {a}")
    return a.cookies


def session_headers(api, content_type="application/json"):
    """The headers of a request with the session of `api` (a soakload.Api that logged in)."""
    h = {"Cookie": sl.cookie_header(api.cookies)}
    if api.csrf:
        h["X-CSRF-Token"] = api.csrf
    if content_type:
        h["Content-Type"] = content_type
    return h


def as_admin(api, method, path, body=None, content_type="application/json", timeout=60.0):
    """A request with the admin session of `api`; the body as given (text or bytes, not re-encoded)."""
    return request(api.port, method, path, body, session_headers(api, content_type), timeout=timeout)


def parse_answers(data):
    """The HTTP answers in `data` (Content-Length or chunked bodies), in order; a trailing
    incomplete one as Answer(None, {}, rest)."""
    out = []
    while data:
        head, sep, rest = data.partition(b"\r\n\r\n")
        m = re.match(rb"HTTP/1\.[01] (\d{3})", head)
        if not sep or not m:
            out.append(Answer(None, {}, data))
            break
        headers = {}
        for line in head.split(b"\r\n")[1:]:
            k, _, v = line.decode("latin-1").partition(":")
            headers.setdefault(k.strip().lower(), v.strip())
        if "chunked" in headers.get("transfer-encoding", "").lower():
            body = b""
            while True:
                size_line, sep, rest = rest.partition(b"\r\n")
                try:
                    n = int(size_line.split(b";")[0], 16)
                except ValueError:
                    n = -1
                if not sep or n < 0 or len(rest) < n + 2:
                    out.append(Answer(None, headers, data))
                    return out
                body, rest = body + rest[:n], rest[n + 2:]
                if n == 0:
                    break
        else:
            n = int(headers.get("content-length", "0") or 0)
            body, rest = rest[:n], rest[n:]
        out.append(Answer(int(m.group(1)), headers, body))
        data = rest
    return out


def read_until_closed(sock, timeout):
    """Everything the peer sends until it closes (a reset counts as closed): (bytes, closed)."""
    deadline = time.monotonic() + timeout
    data = b""
    while True:
        left = deadline - time.monotonic()
        if left <= 0:
            return data, False
        sock.settimeout(left)
        try:
            chunk = sock.recv(65536)
        except socket.timeout:
            return data, False
        except (ConnectionResetError, BrokenPipeError):
            return data, True
        if not chunk:
            return data, True
        data += chunk


def read_one_answer(sock, timeout):
    """The first complete HTTP answer on `sock` within `timeout` s, or None."""
    deadline = time.monotonic() + timeout
    data = b""
    while True:
        answers = parse_answers(data)
        if answers and answers[0].status is not None:
            return answers[0]
        left = deadline - time.monotonic()
        if left <= 0:
            return None
        sock.settimeout(left)
        try:
            chunk = sock.recv(65536)
        except (socket.timeout, ConnectionResetError, BrokenPipeError):
            return None
        if not chunk:
            return None
        data += chunk


def nested(depth, leaf="0"):
    """JSON text of `depth` nested arrays (built as text: json.dumps would recurse)."""
    return "[" * depth + leaf + "]" * depth


def nested_objects(depth, leaf="0"):
    return '{"a":' * depth + leaf + "}" * depth


def with_member(document, name, value_text):
    """The JSON text of the object `document` with one more member whose value is JSON text."""
    text = json.dumps(document)
    assert text.endswith("}")
    return text[:-1] + (", " if len(text) > 2 else "") + json.dumps(name) + ": " + value_text + "}"


def calibration_upload(name, calibration_text, activate=False):
    return '{"name": %s, "activate": %s, "calibration": %s}' % (json.dumps(name), json.dumps(activate),
                                                              calibration_text)


def png_noise(side):
    """A grayscale PNG of random pixels, side x side (about side^2 bytes: noise does not compress)."""
    raw = b"".join(b"\0" + os.urandom(side) for _ in range(side))

    def chunk(kind, data):
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))

    return (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", side, side, 8, 0, 0, 0, 0)) +
            chunk(b"IDAT", zlib.compress(raw, 1)) + chunk(b"IEND", b""))


# ---- the live view's WebSocket -------------------------------------------------------------------


def live_socket(port, cookies, origin=None, source=None, read=False):
    """GET /api/live with Upgrade: websocket from `source`, with the session's cookie and an optional
    Origin: a soakload.WsViewer that keeps a refusal's status rather than raising (`status` 101: a
    viewer; `head`: the answer). With read=True a viewer reads and acknowledges every frame and
    answers pings (a receive may wait 30 s); else it never reads."""
    return sl.WsViewer(port, cookies, read=read, source=source, origin=origin, refused_ok=True, read_timeout=30.0)


# ---- the other ports, watched while the web port is attacked -----------------------------------


def modbus_read(port, timeout=5.0):
    """One pymodbus read of the result block on a new connection: its registers (AssertionError
    when it is not answered)."""
    from pymodbus.client import ModbusTcpClient
    c = ModbusTcpClient("127.0.0.1", port=port, timeout=timeout)
    try:
        if not c.connect():
            raise AssertionError("pymodbus cannot connect")
        try:
            rr = c.read_input_registers(0, sl.RESULT_REGISTERS, slave=1)
        except Exception as e:  # pymodbus raises ConnectionException and others
            raise AssertionError(f"pymodbus read: {type(e).__name__}: {e}") from e
        if rr.isError():
            raise AssertionError(f"pymodbus read: {rr}")
        return rr.registers
    finally:
        c.close()


def stream_results(port, n, timeout=15.0):
    """An AMR controller from 127.0.0.1: HELLO, SUBSCRIBE, then n RESULTs within `timeout` s
    (AssertionError saying what came instead)."""
    deadline = time.monotonic() + timeout
    try:
        amr = sl.StreamConnection(port)
    except OSError as e:
        raise AssertionError(f"the stream port refuses a connection: {e}") from e
    try:
        amr.hello()
        mtype, payload = amr.receive()
        if mtype == sl.wire.ERROR:
            raise AssertionError("the stream port's answer to HELLO: ERROR %d %s" % sl.error_message(payload))
        if mtype != sl.wire.HELLO:
            raise AssertionError(f"the stream port's answer to HELLO: type {mtype}")
        amr.subscribe()
        results = 0
        while results < n:
            if time.monotonic() > deadline:
                raise AssertionError(f"{results} of {n} RESULTs within {timeout} s")
            amr.sock.settimeout(max(0.1, deadline - time.monotonic()))
            mtype, payload = amr.receive()
            if mtype == sl.wire.ERROR:
                raise AssertionError("ERROR %d %s instead of RESULTs" % sl.error_message(payload))
            results += mtype == sl.wire.RESULT
    except (OSError, EOFError) as e:
        raise AssertionError(f"the stream connection: {type(e).__name__}: {e}") from e
    finally:
        amr.close()


class Witness:
    """A `fima client` subscribed to the stream for the class's life; check(): a pymodbus read on
    a new connection is answered and the subscriber gets more RESULTs."""

    def __init__(self, server):
        self.server = server
        self.stream = sl.FimaClient(FIMA, server.ports["stream"], "witness")
        self.stream.wait_results(3, LIMIT)

    def check(self, what):
        try:
            modbus_read(self.server.ports["modbus"])
        except AssertionError as e:
            raise AssertionError(f"{what}: Modbus not served: {e}") from e
        n = self.stream.snapshot()["results"]
        try:
            self.stream.wait_results(n + 5, 20)
        except AssertionError as e:
            raise AssertionError(f"{what}: the stream subscriber got no more RESULTs ({e}); "
                                 f"it says {self.stream.stderr!r}") from e

    def stop(self):
        self.stream.stop()


# ---- one server per class --------------------------------------------------------------------------


class ServedCase(unittest.TestCase):
    """One `fima serve` of the replay for the class; its admin set up (SETUP) as ADMIN with
    sl.PASSWORD, as cls.api; a Witness on the other ports (WITNESS)."""

    SETUP = True
    WITNESS = True
    ADMIN = "admin"

    @classmethod
    def setUpClass(cls):
        cls.tmp = tempfile.TemporaryDirectory(prefix="fima-hostile-")
        cls.server = sl.Server(FIMA, cls.tmp.name, "--status-interval", "1", "--loop", camera=_replay["dir"])
        cls.web = cls.server.ports["web"]
        cls.api = None
        cls.witness = None
        try:
            cls.server.wait_ready(LIMIT)
            if cls.SETUP:
                cls.api = sl.Api(cls.web).setup_admin(user=cls.ADMIN, code=cls.server.setup_code)
            if cls.WITNESS:
                cls.witness = Witness(cls.server)
        except BaseException:
            cls.cleanUpServer()
            raise

    @classmethod
    def cleanUpServer(cls):
        if cls.witness:
            cls.witness.stop()
        code, took = cls.server.stop(timeout=LIMIT)
        log = cls.server.log_text()
        cls.server.close()
        cls.tmp.cleanup()
        return code, took, log

    @classmethod
    def tearDownClass(cls):
        code, took, log = cls.cleanUpServer()
        if code != 0:
            raise AssertionError(f"fima serve: exit code {code} after SIGTERM ({took:.1f} s):\n{log[-4000:]}")

    def setUp(self):
        if self.server.proc.poll() is not None:
            self.fail(f"fima serve exited with {self.server.proc.returncode} in an earlier test of the class:\n"
                      f"{self.log_tail()}")

    def send(self, what, *args, **kwargs):
        """as_admin(*args), a dropped connection as a failure saying whether the server died."""
        try:
            return as_admin(*args, **kwargs)
        except (OSError, http.client.HTTPException) as e:
            time.sleep(0.5)
            code = self.server.proc.poll()
            died = f"fima serve exited with {code}" if code is not None else "fima serve still runs"
            self.fail(f"{what}: {type(e).__name__}: {e} ({died}):\n{self.log_tail()}")

    def log_tail(self, n=3000):
        return self.server.log_text()[-n:]

    def assert_alive(self, what):
        self.assertIsNone(self.server.proc.poll(), f"{what}: fima serve exited:\n{self.log_tail()}")
        a = request(self.web, "GET", "/api/auth/state", timeout=10)
        self.assertEqual(a.status, 200, f"{what}: GET /api/auth/state after it: {a}")

    def witness_check(self, what):
        if self.witness:
            self.witness.check(what)

    def events(self, **query):
        q = "&".join(f"{k}={v}" for k, v in {"limit": 100000, **query}.items())
        status, body = self.api.get(f"/api/events?{q}")
        self.assertEqual(status, 200, body)
        return body["events"]


def leak_free(testcase, message, what):
    """The error message names no file path and no SQL."""
    testcase.assertNotIn("/", message, f"{what}: the message shows a path: {message!r}")
    testcase.assertNotIn("sqlite", message.lower(), f"{what}: the message shows the store: {message!r}")
    for word in ("SELECT", "INSERT"):
        testcase.assertNotIn(word, message, f"{what}: the message shows SQL: {message!r}")


class JsonBodies(ServedCase):
    def assert_depth_refused(self, answer, what):
        """400 saying the body is nested too deep (the parser's limit refuses it, not a later check),
        with no path and no SQL in the message."""
        self.assertEqual(answer.status, 400, f"{what}: {answer}")
        message = answer.error()
        self.assertIsInstance(message, str, f"{what}: {answer}")
        self.assertRegex(message, re.compile("deep|depth", re.I), f"{what}: the message says why")
        leak_free(self, message, what)

    def test_01_deeply_nested_json_is_refused_with_a_clear_400(self):
        cal = _replay["calibration"]
        backup = self.api.get("/api/config/backup")
        self.assertEqual(backup[0], 200, backup)
        names = iter(range(1, 1000))  # a new calibration name each time: a name taken is a 400 too
        # Each route's body with a member of the given JSON text, and the depth that member is at.
        routes = {
            "POST /api/calibrations": (lambda value: ("POST", "/api/calibrations", calibration_upload(
                f"deep-{next(names)}", with_member(cal, "x-deep", value))), 2),
            "POST /api/config/restore": (lambda value: ("POST", "/api/config/restore",
                                                        with_member(backup[1], "x-deep", value)), 1),
            "PUT /api/settings": (lambda value: ("PUT", "/api/settings", '{"docking.geometry": %s}' % value), 1),
        }

        # 65 deep (one past the limit of 64), as arrays and as objects: 400.
        for what, (make, above) in routes.items():
            for shape in (nested, nested_objects):
                with self.subTest(f"{what}, 65 deep ({shape.__name__})"):
                    method, path, body = make(shape(65 - above))
                    self.assert_depth_refused(self.send(what, self.api, method, path, body),
                                              f"{what}, 65 deep ({shape.__name__})")

        # 1 000 deep in a few KB: refused, so never stored and never served back.
        with self.subTest("POST /api/calibrations, 1 000 deep"):
            before = {c["id"] for c in self.api.get("/api/calibrations")[1]["calibrations"]}
            method, path, body = routes["POST /api/calibrations"][0](nested_objects(998))
            what = f"POST /api/calibrations, 1 000 deep ({len(body)} bytes)"
            a = self.send(what, self.api, method, path, body)
            got = a.json() or {}
            if a.status == 201 and "id" in got:
                served = request(self.web, "GET", f"/api/calibrations/{got['id']}", headers=session_headers(self.api))
                self.fail(f"{what}: stored as calibration {got['id']}, and served back ({served.status}, "
                          f"{len(served.body)} bytes)")
            self.assert_depth_refused(a, what)
            after = {c["id"] for c in self.api.get("/api/calibrations")[1]["calibrations"]}
            self.assertEqual(after, before, "nothing stored")
        with self.subTest("PUT /api/settings, 1 000 deep"):
            geometry = {s["key"]: s["value"] for s in self.api.get("/api/settings")[1]["settings"]}["docking.geometry"]
            method, path, body = routes["PUT /api/settings"][0](nested_objects(999))
            self.assert_depth_refused(self.send("PUT /api/settings, 1 000 deep", self.api, method, path, body),
                                      "PUT /api/settings, 1 000 deep")
            got = {s["key"]: s["value"] for s in self.api.get("/api/settings")[1]["settings"]}["docking.geometry"]
            self.assertEqual(got, geometry, "docking.geometry unchanged")

        # 100 000 deep: 400 saying so, and the server lives on. PUT /api/settings takes 64 KiB, which
        # cannot hold 100 000 levels: 413 there, and 30 000 levels (60 KB) instead.
        for what, (make, _) in routes.items():
            with self.subTest(f"{what}, 100 000 deep"):
                method, path, body = make(nested(100_000))
                a = self.send(f"{what}, 100 000 deep", self.api, method, path, body)
                if what == "PUT /api/settings" and a.status == 413:
                    method, path, body = make(nested(30_000))
                    self.assertLess(len(body), 64 * 1024)
                    what += " (30 000 deep: 100 000 is past its 64 KiB)"
                    a = self.send(what, self.api, method, path, body)
                self.assert_depth_refused(a, f"{what}, 100 000 deep")
                self.assert_alive(what)

        self.assert_alive("after the nested bodies")
        self.witness_check("after the nested bodies")

    def test_02_uploads_over_1_mib_within_the_route_limit_pass_the_http_layer(self):
        def check(what, a, accepted=(200, 201, 400)):
            self.assertNotEqual(a.status, 413, f"{what}: refused by the HTTP layer: {a}")
            self.assertIn(a.status, accepted, f"{what}: {a}")
            message = a.error().lower() if a.status >= 400 else ""
            for says in ("body limit", "larger than this endpoint", "too large"):
                self.assertNotIn(says, message, f"{what}: {a}")

        image = png_noise(1800)  # 3.1 MiB
        self.assertGreater(len(image), 3 * MIB)
        what = "POST /api/calibration/wizard/upload, a 3 MiB PNG"
        check(what, self.send(what, self.api, "POST", "/api/calibration/wizard/upload?name=big", image, "image/png"))
        what = "POST /api/calibration/wizard/upload, 3 MiB that is no image"
        check(what, self.send(what, self.api, "POST", "/api/calibration/wizard/upload?name=junk", os.urandom(3 * MIB),
                              "application/octet-stream"))
        check("POST /api/calibration/wizard/upload, a 3 MiB PNG chunked",
              self.chunked("/api/calibration/wizard/upload?name=chunked", image, "image/png"))
        padded = calibration_upload("padded", with_member(_replay["calibration"], "x-padding",
                                                          json.dumps("p" * (3 * MIB))))
        what = "POST /api/calibrations, 3 MiB"
        check(what, self.send(what, self.api, "POST", "/api/calibrations", padded))
        status, backup = self.api.get("/api/config/backup")
        self.assertEqual(status, 200, backup)
        what = "POST /api/config/restore, 3 MiB"
        check(what, self.send(what, self.api, "POST", "/api/config/restore",
                              with_member(backup, "x-padding", json.dumps("p" * (3 * MIB)))))
        csv = "HOSTILE-000001,one\n" + ",,\n" * (MIB // 2)  # 1.5 MiB; line 2 on have no payload
        self.assertGreater(len(csv), MIB)
        what = "POST /api/markers/import, 1.5 MiB"
        check(what, self.send(what, self.api, "POST", "/api/markers/import", csv, "text/csv"))
        # Past a route's limit it is still 413, before the body is sent.
        with sl.connect(self.web) as s:
            h = session_headers(self.api, "image/png")
            s.sendall((f"POST /api/calibration/wizard/upload HTTP/1.1\r\nHost: 127.0.0.1:{self.web}\r\n"
                       + "".join(f"{k}: {v}\r\n" for k, v in h.items())
                       + f"Content-Length: {17 * MIB}\r\n\r\n").encode())
            a = read_one_answer(s, 5.0)
        self.assertIsNotNone(a, "17 MiB declared to a 16 MiB route: no answer within 5 s")
        self.assertEqual(a.status, 413, a)
        self.assert_alive("after the uploads")
        self.witness_check("after the uploads")

    def chunked(self, path, data, content_type, piece=256 * 1024):
        with sl.connect(self.web, timeout=60) as s:
            h = session_headers(self.api, content_type)
            s.sendall((f"POST {path} HTTP/1.1\r\nHost: 127.0.0.1:{self.web}\r\n"
                       + "".join(f"{k}: {v}\r\n" for k, v in h.items())
                       + "Transfer-Encoding: chunked\r\nConnection: close\r\n\r\n").encode())
            try:
                for k in range(0, len(data), piece):
                    part = data[k:k + piece]
                    s.sendall(b"%x\r\n" % len(part) + part + b"\r\n")
                s.sendall(b"0\r\n\r\n")
            except OSError:
                pass  # answered before the end: read what it said
            data, _ = read_until_closed(s, 60)
        answers = parse_answers(data)
        return answers[0] if answers else Answer(None, {}, b"")


class UnauthenticatedBodies(ServedCase):
    ROUTES = (("/api/calibrations", 16 * MIB), ("/api/calibration/wizard/upload", 16 * MIB),
              ("/api/config/restore", 8 * MIB))

    def head(self, path, framing):
        return (f"POST {path} HTTP/1.1\r\nHost: 127.0.0.1:{self.web}\r\nContent-Type: application/json\r\n"
                f"{framing}\r\n\r\n").encode()

    def test_03_a_big_body_without_a_session_is_answered_401_before_it_is_sent(self):
        cases = [(path, f"Content-Length: {n}") for path, n in self.ROUTES]
        cases.append(("/api/calibrations", "Transfer-Encoding: chunked"))
        for path, framing in cases:
            with sl.connect(self.web, ATTACKER) as s:
                t0 = time.monotonic()
                s.sendall(self.head(path, framing))
                a = read_one_answer(s, 2.0)  # the body is never sent
                took = time.monotonic() - t0
            self.assertIsNotNone(a, f"POST {path} with {framing}, no session: no answer within 2 s "
                                    "(the server waits for the body)")
            self.assertEqual(a.status, 401, f"POST {path} with {framing}: {a} after {took:.2f} s")
        self.assert_alive("after the unsent bodies")

    def test_03b_twelve_big_unauthenticated_bodies_at_once_leave_the_memory_alone(self):
        def sample():
            return self.server.rss_kb()

        base = statistics.median(sample() for _ in range(5))
        peak = [base]
        done = threading.Event()

        def sampler():
            while not done.is_set():
                try:
                    peak[0] = max(peak[0], sample())
                except (OSError, AssertionError):
                    return
                time.sleep(0.02)

        results = [None] * 12
        piece = os.urandom(MIB)

        def client(k):
            chunked = k % 2 == 1
            path = self.ROUTES[0][0]
            try:
                s = sl.connect(self.web, ATTACKER, timeout=30)
            except OSError as e:
                results[k] = f"connect: {e}"
                return
            with s:
                sent = 0
                try:
                    s.sendall(self.head(path, "Transfer-Encoding: chunked" if chunked else
                                        f"Content-Length: {16 * MIB}"))
                    for _ in range(16):
                        s.sendall(b"%x\r\n" % len(piece) + piece + b"\r\n" if chunked else piece)
                        sent += 1
                    if chunked:
                        s.sendall(b"0\r\n\r\n")
                except OSError:
                    pass  # refused and closed before the whole body: as it should
                a = read_one_answer(s, 30.0)
                results[k] = (a.status if a else None, sent)

        sampling = threading.Thread(target=sampler, daemon=True)
        sampling.start()
        clients = [threading.Thread(target=client, args=(k,), daemon=True) for k in range(12)]
        for t in clients:
            t.start()
        self.witness_check("while 12 clients send 16 MiB bodies without a session")
        for t in clients:
            t.join(90)
        time.sleep(0.5)
        after = sample()
        done.set()
        sampling.join(5)
        self.assertFalse(any(t.is_alive() for t in clients), "a client is still sending after 90 s")
        grown_mb = (peak[0] - base) / 1024
        self.assertLessEqual(grown_mb, 64, f"resident memory grew by {grown_mb:.0f} MB at its peak (from "
                                           f"{base / 1024:.0f} MB); each client's (status, MiB sent): {results}")
        self.assertLessEqual((after - base) / 1024, 64, f"resident memory after: {after / 1024:.0f} MB")
        statuses = {r[0] for r in results if isinstance(r, tuple)} - {None}
        self.assertLessEqual(statuses, {401}, f"each client's (status, MiB sent): {results}")
        self.assert_alive("after the 12 bodies")


class Logins(ServedCase):
    def test_04_the_login_backoff_blocks_the_attacker_not_the_admin(self):
        statuses = []
        last = None
        for _ in range(20):
            last = login(self.web, "admin", "not-the-password", source=ATTACKER)
            statuses.append(last.status)
        self.assertLessEqual(set(statuses), {401, 429}, statuses)
        self.assertEqual(last.status, 429, f"the attacker's 20th attempt: {statuses}")
        retry = last.headers.get("retry-after", "")
        self.assertTrue(retry.isdigit() and int(retry) >= 1, f"Retry-After: {retry!r}")
        good = login(self.web, "admin", sl.PASSWORD, source="127.0.0.1")
        self.assertEqual(good.status, 200, f"the admin from 127.0.0.1 after the attack: {good}")
        self.assertIn("csrf_token", good.json() or {})

    def test_09_an_unknown_user_and_a_wrong_password_take_the_same_time(self):
        # Each attempt from its own address (127.0.0.10 ...): the back-off (after 3 failures per
        # address and per user and address) never answers one.
        for user in ("warm-up", "admin"):  # the first of each kind, not timed
            login(self.web, user, "not-the-password", source="127.0.0.9")
        unknown, wrong, statuses = [], [], []
        for k in range(7):
            for user, times, address in ((f"nobody-{k}", unknown, f"127.0.0.{10 + 2 * k}"),
                                         ("admin", wrong, f"127.0.0.{11 + 2 * k}")):
                t0 = time.perf_counter()
                a = login(self.web, user, "not-the-password", source=address)
                times.append(time.perf_counter() - t0)
                statuses.append(a.status)
        # The fastest of each: what the login costs without the machine's other load (a shared CI
        # machine doubles single attempts at random). The defect this guards against, an unknown
        # user answered without hashing, is 1 ms against 50-100 ms: far beyond the 50 % allowed.
        mu, mw = min(unknown), min(wrong)
        self.assertEqual(set(statuses), {401}, f"every attempt refused as a wrong password (the back-off must "
                                               f"not answer one): {statuses}; fastest: unknown user "
                                               f"{mu * 1000:.0f} ms, wrong password {mw * 1000:.0f} ms")
        diff = abs(mu - mw) / max(mu, mw)
        self.assertLess(diff, 0.5, f"fastest login: unknown user {mu * 1000:.0f} ms, wrong password "
                                   f"{mw * 1000:.0f} ms ({diff:.0%} apart); unknown {unknown}, wrong {wrong}")

    def test_10_refused_logins_from_one_address_add_few_events(self):
        before = len(self.events(source="web"))
        statuses = [login(self.web, "admin", f"guess-{k}", source="127.0.0.5").status for k in range(300)]
        self.assertLessEqual(set(statuses), {401, 429}, statuses)
        added = len(self.events(source="web")) - before
        self.assertLessEqual(added, 12, f"300 refused logins from one address added {added} web events")
        self.witness_check("after 300 refused logins")

    def test_10b_hostile_user_names_forge_no_log_line(self):
        for user, address in (("A" * 60_000, "127.0.0.50"), ("evil\nFAKE LOG LINE", "127.0.0.51"),
                              ("evil\r\nFAKE LOG LINE CR", "127.0.0.52")):
            a = login(self.web, user, "not-the-password", source=address)
            self.assertTrue(400 <= a.status < 500, f"login as {user[:20]!r}...: {a}")
        self.assert_alive("after the hostile user names")
        time.sleep(0.5)  # the log is written as it happens; a moment for the pipe
        lines = self.server.log_text().split("\n")
        long_lines = [f"{len(line.encode())} bytes: {line[:120]!r}..." for line in lines if len(line.encode()) > 1024]
        self.assertEqual(long_lines, [], "log lines longer than 1 KB")
        forged = [line for line in lines if line.lstrip("\r").startswith("FAKE")]
        self.assertEqual(forged, [], "log lines a user name started")


class HttpConnections(ServedCase):
    HEADER_DEADLINE = 5.0
    MARGIN = 3.0

    def test_05_slowloris_from_one_address_locks_no_one_else_out(self):
        socks, opened = [], []
        try:
            for _ in range(80):
                s = sl.connect(self.web, ATTACKER)
                s.sendall(f"GET / HTTP/1.1\r\nHost: 127.0.0.1:{self.web}\r\n".encode())  # and no more
                socks.append(s)
                opened.append(time.monotonic())
            first_data, closed, data = [None] * 80, [None] * 80, [b""] * 80
            sel = selectors.DefaultSelector()
            for k, s in enumerate(socks):
                s.setblocking(False)
                sel.register(s, selectors.EVENT_READ, k)
            stop_at = opened[-1] + self.HEADER_DEADLINE + self.MARGIN + 4.0

            def reader():
                while time.monotonic() < stop_at and None in closed:
                    for key, _ in sel.select(timeout=0.2):
                        k = key.data
                        try:
                            chunk = socks[k].recv(65536)
                        except BlockingIOError:
                            continue
                        except OSError:
                            chunk = b""
                        now = time.monotonic()
                        if chunk and first_data[k] is None:
                            first_data[k] = now
                        data[k] += chunk
                        if not chunk:
                            closed[k] = now
                            sel.unregister(socks[k])

            watching = threading.Thread(target=reader, daemon=True)
            watching.start()
            self.witness_check("during the slowloris")
            probes = []
            for k in range(10):
                t0 = time.monotonic()
                try:
                    probes.append(request(self.web, "GET", "/api/auth/state", timeout=5).status)
                except OSError as e:
                    probes.append(f"{type(e).__name__}: {e}")
                time.sleep(max(0.0, 1.0 - (time.monotonic() - t0)))
            watching.join(stop_at - time.monotonic() + 5)
            sel.close()
        finally:
            for s in socks:
                s.close()
        self.assertEqual(probes, [200] * 10, "GET /api/auth/state from 127.0.0.1 during the slowloris")
        refused = [k for k in range(80) if (first_data[k] is not None and first_data[k] - opened[k] < 2.0
                                            and data[k].startswith(b"HTTP/1.1 503"))
                   or (closed[k] is not None and closed[k] - opened[k] < 2.0)]
        early_answers = {data[k][:12] for k in refused if data[k]}
        self.assertLessEqual(early_answers, {b"HTTP/1.1 503"}, "what the refused ones were answered")
        self.assertGreaterEqual(len(refused), 64, f"{80 - len(refused)} of 80 half-open connections from one "
                                                  "address admitted (at most 16)")
        late = [(k, None if closed[k] is None else round(closed[k] - opened[k], 1)) for k in range(80)
                if closed[k] is None or closed[k] - opened[k] > self.HEADER_DEADLINE + self.MARGIN]
        self.assertEqual(late, [], f"half-open connections not closed within {self.HEADER_DEADLINE} s + "
                                   f"{self.MARGIN} s (index, seconds open)")
        self.witness_check("after the slowloris")

    def exchange(self, raw, timeout=8.0):
        """Sends raw bytes on a new connection; (the answers, whether the server closed it)."""
        with sl.connect(self.web) as s:
            s.sendall(raw)
            data, closed = read_until_closed(s, timeout)
        return parse_answers(data), closed

    def test_11_smuggled_and_hostless_requests_get_one_400(self):
        host = f"127.0.0.1:{self.web}"
        inner = f"GET /api/auth/state HTTP/1.1\r\nHost: {host}\r\n\r\n"
        for te in ("xchunked", "chunked, identity"):
            raw = (f"POST /api/auth/login HTTP/1.1\r\nHost: {host}\r\nContent-Type: application/json\r\n"
                   f"Transfer-Encoding: {te}\r\n\r\n{inner}").encode()
            answers, closed = self.exchange(raw)
            self.assertEqual([a.status for a in answers], [400], f"Transfer-Encoding: {te}: {answers}")
            self.assertTrue(closed, f"Transfer-Encoding: {te}: the connection stays open after the 400")
        for what, raw in (("no Host", "GET /api/auth/state HTTP/1.1\r\n\r\n"),
                          ("two Host headers",
                           f"GET /api/auth/state HTTP/1.1\r\nHost: {host}\r\nHost: {host}\r\n\r\n")):
            with sl.connect(self.web) as s:
                s.sendall(raw.encode())
                a = read_one_answer(s, 5.0)
            self.assertIsNotNone(a, f"{what}: no answer within 5 s")
            self.assertEqual(a.status, 400, f"{what}: {a}")
        self.assert_alive("after the smuggling attempts")
        self.witness_check("after the smuggling attempts")


class FirstStart(ServedCase):
    SETUP = False
    WITNESS = False

    def state(self, **kw):
        a = request(self.web, "GET", "/api/auth/state", **kw)
        return a.status, a.json() or {}

    def setup(self, body, headers=None):
        h = {"Content-Type": "application/json", **(headers or {})}
        return request(self.web, "POST", "/api/auth/setup", json.dumps(body), h)

    def test_06_setup_needs_the_one_time_code_and_this_readers_host(self):
        code = self.server.setup_code(timeout=10.0)
        self.assertIsNotNone(code, f"no `setup code: XXXX-XXXX` in the log, no setup-code file:\n{self.log_tail()}")
        code_file = os.path.join(os.path.dirname(self.server.db), "setup-code")
        self.assertTrue(os.path.exists(code_file), f"no {code_file}")
        with open(code_file) as f:
            self.assertEqual(f.read().strip(), code, "the file holds the logged code")
        status, state = self.state()
        self.assertEqual((status, state.get("setup_required")), (200, True), state)

        # DNS rebinding: the attacker's name resolving to this reader; the browser sends its Host
        # (and Origin). Refused even with the right code.
        evil = {"Host": "reader.attacker.example", "Origin": "http://reader.attacker.example"}
        a = request(self.web, "GET", "/api/auth/state", headers={"Host": "reader.attacker.example"})
        self.assertTrue(400 <= a.status < 500, f"GET with Host: reader.attacker.example: {a}")
        body = {"user": "admin", "password": sl.PASSWORD, "code": code}
        a = self.setup(body, evil)
        self.assertTrue(400 <= a.status < 500, f"setup through Host: reader.attacker.example: {a}")
        self.assertTrue(self.state()[1].get("setup_required"), "an account was made through the foreign Host")

        # Without the code, with a wrong one: 403, no account.
        a = self.setup({"user": "admin", "password": sl.PASSWORD})
        self.assertEqual(a.status, 403, f"setup without a code: {a}")
        self.assertTrue(self.state()[1].get("setup_required"), "an account was made without the code")
        wrong = "ZZZZ-ZZZZ" if code != "ZZZZ-ZZZZ" else "YYYY-YYYY"
        a = self.setup({**body, "code": wrong})
        self.assertEqual(a.status, 403, f"setup with a wrong code: {a}")
        self.assertTrue(self.state()[1].get("setup_required"), "an account was made with a wrong code")

        # With it: 201, and the file goes.
        a = self.setup(body)
        self.assertEqual(a.status, 201, f"setup with the code: {a}")
        self.assertEqual((a.json() or {}).get("role"), "admin", a)
        sl.wait_until(lambda: not os.path.exists(code_file), 5, "the setup-code file removed after the setup")
        self.assertFalse(self.state()[1].get("setup_required"))
        a = self.setup(body)
        self.assertIn(a.status, (403, 409), f"a second setup with the used code: {a}")
        self.assertEqual(login(self.web, "admin", sl.PASSWORD).status, 200)


class LiveView(ServedCase):
    def test_07_the_live_view_refuses_foreign_origins_and_a_fifth_viewer(self):
        origin = f"http://127.0.0.1:{self.web}"
        foreign = live_socket(self.web, self.api.cookies, origin="http://127.0.0.1:1")
        try:
            self.assertEqual(foreign.status, 403, f"Origin http://127.0.0.1:1: {foreign.head[:200]!r}")
        finally:
            foreign.stop()
        opened = []
        try:
            viewers = [live_socket(self.web, self.api.cookies, origin=origin, read=True) for _ in range(4)]
            opened += viewers
            self.assertEqual([v.status for v in viewers], [101] * 4, "4 viewers of one session (its own Origin)")
            for v in viewers:
                v.wait_messages(2, LIMIT)
            fifth = live_socket(self.web, self.api.cookies, origin=origin)
            opened.append(fifth)
            self.assertIn(fifth.status, (429, 503), f"a fifth viewer of the session: {fifth.head[:200]!r}")

            # Many more: the same session again, and 4 more sessions of 6 each (each from its own
            # address: one address holds 16 connections at most).
            statuses = []
            for _ in range(10):
                s = live_socket(self.web, self.api.cookies, origin=origin)
                opened.append(s)
                statuses.append(s.status)
            self.assertLessEqual(set(statuses), {429, 503}, f"more viewers of the full session: {statuses}")
            for k in range(4):
                address = f"127.0.0.{60 + k}"
                cookies = login_cookies(self.web, self.ADMIN, sl.PASSWORD, address)
                got = []
                for _ in range(6):
                    s = live_socket(self.web, cookies, origin=origin, source=address)
                    opened.append(s)
                    got.append(s.status)
                self.assertLessEqual(set(got), {101, 429, 503}, f"session {k + 2}: {got}")
                self.assertLessEqual(got.count(101), 4, f"session {k + 2}: {got}")

            # An AMR controller is still let in on the stream port, and gets RESULTs.
            stream_results(self.server.ports["stream"], 3)
            self.witness_check("with many live view sockets open")
            for v in viewers:
                n = v.snapshot()["messages"]
                v.wait_messages(n + 1, LIMIT)
        finally:
            for s in opened:
                s.stop()
        self.assert_alive("after the live view sockets")


class Admission(ServedCase):
    WITNESS = False

    def test_08_silent_stream_connections_lock_no_amr_out(self):
        silent = []
        try:
            for _ in range(32):
                silent.append(sl.connect(self.server.ports["stream"], ATTACKER))
            time.sleep(0.3)  # accepted by the server; they never say HELLO (its deadline: 2 s)
            stream_results(self.server.ports["stream"], 3)
        finally:
            for s in silent:
                s.close()

    def test_08b_silent_modbus_connections_lock_no_plc_out(self):
        silent = []
        try:
            for _ in range(16):
                silent.append(sl.connect(self.server.ports["modbus"], ATTACKER))
            time.sleep(0.3)
            regs = modbus_read(self.server.ports["modbus"])
            self.assertEqual(len(regs), sl.RESULT_REGISTERS)
        finally:
            for s in silent:
                s.close()


class Audit(ServedCase):
    WITNESS = False
    ADMIN = "auditor-7"

    def newest_id(self):
        events = self.events(limit=1)
        return events[0]["id"] if events else 0

    def test_12_calibration_and_marker_changes_are_audited_with_the_user(self):
        missing = []

        def audited(what, since, *names):
            """A new event naming the user (and one of `names`, the thing changed)."""
            events = [e for e in self.events(limit=1000) if e["id"] > since]
            texts = [e["message"] + " " + json.dumps(e.get("data")) for e in events]
            if not any(self.ADMIN in t and (not names or any(str(n) in t for n in names)) for t in texts):
                missing.append(f"{what}: no event naming '{self.ADMIN}' and {names}; new events: "
                               f"{[e['message'] for e in events]}")

        cal = json.dumps(_replay["calibration"])
        since = self.newest_id()
        a = as_admin(self.api, "POST", "/api/calibrations", calibration_upload("audit-cal-a", cal))
        self.assertEqual(a.status, 201, a)
        id_a = a.json()["id"]
        audited("calibration stored", since, "audit-cal-a", id_a)

        since = self.newest_id()
        a = as_admin(self.api, "POST", f"/api/calibrations/{id_a}/activate", "{}")
        self.assertEqual(a.status, 200, a)
        audited("calibration activated", since, "audit-cal-a", id_a)

        a = as_admin(self.api, "POST", "/api/calibrations", calibration_upload("audit-cal-b", cal))
        self.assertEqual(a.status, 201, a)
        id_b = a.json()["id"]
        since = self.newest_id()
        a = as_admin(self.api, "DELETE", f"/api/calibrations/{id_b}", content_type=None)
        self.assertEqual(a.status, 200, a)
        audited("calibration deleted", since, "audit-cal-b", id_b)

        since = self.newest_id()
        a = as_admin(self.api, "POST", "/api/markers", json.dumps({"payload": "AUDIT-M1", "name": "one", "note": ""}))
        self.assertEqual(a.status, 201, a)
        audited("marker added", since, "AUDIT-M1")

        since = self.newest_id()
        a = as_admin(self.api, "DELETE", "/api/markers/AUDIT-M1", content_type=None)
        self.assertEqual(a.status, 200, a)
        audited("marker deleted", since, "AUDIT-M1")

        since = self.newest_id()
        a = as_admin(self.api, "POST", "/api/markers/import", "AUDIT-M2,two\nAUDIT-M3,three\n", "text/csv")
        self.assertEqual(a.status, 200, a)
        self.assertEqual((a.json() or {}).get("added"), 2, a)
        audited("markers imported", since)

        self.assertEqual(missing, [], "changes without an audit event naming the user")


def main():
    global FIMA
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--fima", required=True, help="the fima program under test")
    args, rest = parser.parse_known_args()
    FIMA = os.path.abspath(args.fima)
    try:
        from pymodbus.client import ModbusTcpClient  # noqa: F401
    except ImportError as e:
        print(f"hostile_e2e: python3-pymodbus is missing or broken ({e}); packaging/install-deps.sh installs it",
              file=sys.stderr)
        return 1
    return sl.run_unittests("hostile_e2e", rest)


if __name__ == "__main__":
    sys.exit(main())
