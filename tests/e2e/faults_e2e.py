#!/usr/bin/python3
"""Faults survived by the real `fima serve` (docs/reliability.md, "Faults").

- CameraVanishes: the replay folder renamed away while serving, then back: the service says so
  (status, log, Modbus fault bit), keeps its listeners and clients, and reads again.
- StoreUnwritable: the store's disk full (a small tmpfs, when this process may mount one) and the
  store read-only (the immutable attribute): settings changes are refused with a clear error,
  poses go on, the Modbus fault bit says it, nothing acknowledged is lost; writable again, changes
  work again.
- KillDuringWrites: kill -9 while settings and markers are written over HTTP; after a restart
  every acknowledged write is there.
- HostileClients: connections that never send, never read, send half a frame or go away in the
  middle of one, on the stream, Modbus and HTTP/WebSocket ports: the others are served meanwhile,
  and the idle ones are closed at their timeouts.
- SigtermUnderLoad: the soak's load (tests/soak/soakload.py, browsers replaced by WebSocket
  clients) and SIGTERM: exit 0 within a bound, the store intact.
- SigtermDrains: 32 subscribers under load and SIGTERM: every one ends on the last result the
  service published, then ShuttingDown.
- ReplayEmpties: a --loop replay's images removed (the folder kept), then put back: a lost
  camera (status, error event, Modbus fault and no ready, no pose shown), retried and reading again.
- ReplayFinishes: a replay without --loop at its end: the "finished" state (status, event, Modbus
  finished bit, ready and pose cleared, no fault), held, the listeners serving.
- LiveRegistry: markers added and removed with `fima config` while serving are read within a
  second; a setting changed that way reloads nothing.
- CorruptFrames: corrupt and truncated images in a --loop replay: each skipped, counted on every
  interface (status, Modbus 77-78, stream counters), named in rate-limited warning events; every
  image corrupt: a lost camera; the files repaired: reading again, the count stops.
- StoreRemoved: the store's file removed, or replaced by a backup (mv), under the running server:
  the fault bit, an error event and "file_gone" in the status, every later change refused,
  reads, poses and logins on; after the restart nothing acknowledged is missing.
- FullDiskAtStart: an existing store on a full tmpfs (as root) at start-up: the server starts,
  reads the store, Modbus has the fault bit, /api/status says disk_full, changes are refused;
  room freed: writable again and the fault cleared.

Every wait is on a condition with a generous limit (the suite runs under ASan too).
Usage: faults_e2e.py --fima PATH [unittest arguments, e.g. a test class name]
"""

import argparse
import json
import os
import signal
import socket
import sqlite3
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
READY, POSE_VALID, FAULT = 1 << 0, 1 << 2, 1 << 5
FINISHED = 1 << 11  # map version 2: a replay without --loop reached its end
IMAGE_DEGRADED = 1 << 12  # map version 3: too dark or too noisy for valid poses
LIMIT = 60.0  # seconds for any condition to come true (ASan is slow)


def modbus_client(port):
    from pymodbus.client import ModbusTcpClient
    c = ModbusTcpClient("127.0.0.1", port=port, timeout=5)
    if not c.connect():
        raise AssertionError("pymodbus cannot connect")
    return c


def status_word(c):
    rr = c.read_input_registers(0, 3, slave=1)
    if rr.isError():
        raise AssertionError(f"Modbus read: {rr}")
    return rr.registers[0]


def modbus_sequence(c):
    rr = c.read_input_registers(0, 4, slave=1)
    if rr.isError():
        raise AssertionError(f"Modbus read: {rr}")
    return (rr.registers[2] << 16) | rr.registers[3]


class ServerCase(unittest.TestCase):
    """A folder, a server in it (started by the test), stopped with SIGTERM at the end."""

    def setUp(self):
        self.tmp = tempfile.TemporaryDirectory(prefix="fima-faults-")
        self.addCleanup(self.tmp.cleanup)
        self.dir = self.tmp.name
        self.servers = []

    def start(self, *args, db=None, camera=None, log_name="serve.log"):
        s = sl.Server(FIMA, self.dir, "--status-interval", "1", *args, db=db, camera=camera, log_name=log_name)
        self.servers.append(s)
        self.addCleanup(s.close)
        s.wait_ready(LIMIT)
        return s

    def stop(self, s):
        code, took = s.stop(signal.SIGTERM, timeout=LIMIT)
        self.assertEqual(code, 0, f"exit code after SIGTERM (after {took:.1f} s):\n{s.log_text()[-3000:]}")
        return took

    def config_set(self, db, key, value):
        out = subprocess.run([FIMA, "config", "set", key, str(value), "--db", db], capture_output=True, text=True)
        self.assertEqual(out.returncode, 0, out.stdout + out.stderr)

    def wait(self, condition, what, timeout=LIMIT):
        return sl.wait_until(condition, timeout, what, poll=0.1)


class CameraVanishes(ServerCase):
    def test_the_replay_folder_goes_and_comes_back(self):
        replay = os.path.join(self.dir, "replay")
        subprocess.run([FIMA, "simulate", "--out-dir", replay, "--frames", "12"], check=True, capture_output=True)
        s = self.start("--loop", camera=replay)
        api = sl.Api(s.ports["web"]).setup_admin(code=s.setup_code)
        mb = modbus_client(s.ports["modbus"])
        self.addCleanup(mb.close)
        client = sl.FimaClient(FIMA, s.ports["stream"], "stream")
        self.addCleanup(client.stop)
        client.wait_results(5, LIMIT)
        self.wait(lambda: status_word(mb) & READY and not status_word(mb) & FAULT, "Modbus: ready, no fault")
        self.assertTrue(api.get("/api/status")[1]["service"]["camera_ok"])

        away = replay + ".away"
        os.rename(replay, away)
        self.wait(lambda: not api.get("/api/status")[1]["service"]["camera_ok"], "status: camera_ok false")
        self.wait(lambda: status_word(mb) & FAULT and not status_word(mb) & READY, "Modbus: fault bit, not ready")
        self.wait(lambda: "is gone" in s.log_text(), "the log says the camera is lost")
        # The listeners stay: the subscriber is still connected (heartbeats), new connections of
        # every kind are served.
        self.assertIsNone(client.proc.poll(), f"the subscriber ended: {client.stderr}")
        held = client.snapshot()["results"]
        mb2 = modbus_client(s.ports["modbus"])
        self.assertTrue(status_word(mb2) & FAULT)
        mb2.close()
        self.assertEqual(sl.Api(s.ports["web"]).get("/api/auth/state")[0], 200)
        probe = sl.StreamConnection(s.ports["stream"])
        probe.hello()
        self.assertEqual(probe.receive()[0], sl.wire.HELLO)
        probe.close()

        os.rename(away, replay)
        self.wait(lambda: api.get("/api/status")[1]["service"]["camera_ok"], "status: camera_ok again")
        self.wait(lambda: status_word(mb) & READY and not status_word(mb) & FAULT, "Modbus: ready, fault cleared")
        client.wait_results(held + 10, LIMIT)  # the same subscriber gets results again
        self.wait(lambda: status_word(mb) & POSE_VALID, "Modbus: poses again")
        self.assertIn("is back", s.log_text())
        self.assertIsNone(client.proc.poll())
        self.assertEqual(client.snapshot()["dropped"], 0)
        self.stop(s)


def try_mount_tmpfs(folder, size):
    os.makedirs(folder, exist_ok=True)
    out = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", folder], capture_output=True,
                         text=True)
    return out.returncode == 0, out.stderr.strip()


def chattr(flag, *paths):
    out = subprocess.run(["chattr", flag, *paths], capture_output=True, text=True)
    return out.returncode == 0, out.stderr.strip()


class StoreUnwritable(ServerCase):
    """Settings changes while the store cannot take them."""

    KEY = "web.jpeg_quality"  # live, 10..95, touched by nothing else

    def serving_poses(self, s, mb, client):
        before = client.snapshot()["results"]
        client.wait_results(before + 10, LIMIT)
        self.wait(lambda: status_word(mb) & POSE_VALID, "Modbus: a valid pose")

    def check_refused(self, s, api, value):
        try:
            status, body = api.put("/api/settings", {self.KEY: value})
        except OSError as e:
            raise AssertionError(f"PUT /api/settings: {e}; the server's log:\n{s.log_text()[-3000:]}") from e
        self.assertEqual(status, 500, body)
        self.assertIsInstance(body, dict)
        self.assertIn("nothing of this change was saved", body.get("error", ""), body)
        return body["error"]

    def run_fault(self, s, make_fault, clear_fault, says):
        api = sl.Api(s.ports["web"]).setup_admin(code=s.setup_code)
        mb = modbus_client(s.ports["modbus"])
        self.addCleanup(mb.close)
        client = sl.FimaClient(FIMA, s.ports["stream"], "stream")
        self.addCleanup(client.stop)
        client.wait_results(5, LIMIT)
        acknowledged = {}
        status, body = api.put("/api/settings", {self.KEY: 40})
        self.assertEqual(status, 200, body)
        acknowledged[self.KEY] = 40

        make_fault()
        try:
            message = self.check_refused(s, api, 41)
            self.assertIn(says, message)
            # The service reads on, says the fault on Modbus, and takes a light command (the
            # control block is not stored: it needs no store).
            self.serving_poses(s, mb, client)
            self.wait(lambda: status_word(mb) & FAULT, "Modbus: the fault bit (the store cannot be written)")
            self.assertFalse(mb.write_register(102, 0, slave=1).isError())
            self.assertFalse(mb.write_register(102, 1, slave=1).isError())
            # A refused change leaves the stored value as it was.
            got = {x["key"]: x["value"] for x in api.get("/api/settings")[1]["settings"]}
            self.assertEqual(got[self.KEY], 40)
        finally:
            clear_fault()
        status, body = api.put("/api/settings", {self.KEY: 42})
        self.assertEqual(status, 200, body)
        acknowledged[self.KEY] = 42
        self.wait(lambda: not status_word(mb) & FAULT, "Modbus: the fault bit cleared")
        self.serving_poses(s, mb, client)
        self.assertEqual(client.snapshot()["dropped"], 0)
        self.stop(s)
        # Nothing acknowledged is lost: the store after the stop.
        with sqlite3.connect(f"file:{s.db}?mode=ro", uri=True) as db:
            self.assertEqual(db.execute("PRAGMA integrity_check").fetchone()[0], "ok")
            stored = dict(db.execute("SELECT key, value FROM settings"))
        for k, v in acknowledged.items():
            self.assertEqual(stored.get(k), str(v), k)
        return s

    def test_a_full_disk(self):
        disk = os.path.join(self.dir, "disk")
        ok, why = try_mount_tmpfs(disk, "8m")
        if not ok:
            self.skipTest(f"cannot mount a tmpfs ({why}): needs root (CI runs as root)")
        self.addCleanup(lambda: subprocess.run(["umount", "-l", disk], capture_output=True))
        db = os.path.join(disk, "fima.db")
        s = self.start(db=db)
        filler = os.path.join(disk, "filler")

        def fill():
            fd = os.open(filler, os.O_WRONLY | os.O_CREAT, 0o600)
            try:
                for size in (1 << 16, 512, 1):  # to the last byte
                    try:
                        while os.write(fd, b"\0" * size) > 0:
                            pass
                    except OSError:
                        pass
            finally:
                os.close(fd)

        def free():
            os.remove(filler)

        self.run_fault(s, fill, free, "full")

    def test_a_read_only_store(self):
        db = os.path.join(self.dir, "fima.db")
        s = self.start(db=db)
        # Not the -shm file: SQLite maps it into memory, and a store whose mapped index cannot be
        # written stops the process with SIGBUS (any SQLite program; docs/reliability.md).
        files = [db, db + "-wal"]
        ok, why = chattr("+i", self.dir)
        if not ok:
            self.skipTest(f"cannot set the immutable attribute ({why}): needs CAP_LINUX_IMMUTABLE (root)")
        chattr("-i", self.dir)

        def protect():
            for f in files:
                self.assertTrue(chattr("+i", f)[0], f)
            self.assertTrue(chattr("+i", self.dir)[0])

        def unprotect():
            chattr("-i", self.dir)
            for f in files:
                chattr("-i", f)

        self.addCleanup(unprotect)
        self.run_fault(s, protect, unprotect, "cannot be written (read-only)")

    def test_serving_a_store_that_cannot_be_written(self):
        """A store the service cannot write is refused at start, naming --read-only-store; with it,
        the reader serves and writes nothing."""
        folder = os.path.join(self.dir, "ro")
        os.mkdir(folder)
        db = os.path.join(folder, "fima.db")
        self.config_set(db, "camera.fps", 30)
        ok, why = chattr("+i", db, folder)
        if not ok:
            self.skipTest(f"cannot set the immutable attribute ({why}): needs CAP_LINUX_IMMUTABLE (root)")
        self.addCleanup(lambda: chattr("-i", folder, db))
        with open(db, "rb") as f:
            before = f.read()
        out = subprocess.run([FIMA, "serve", "--db", db, "--run-for", "1"], capture_output=True, text=True,
                             timeout=LIMIT)
        self.assertEqual(out.returncode, 1, out.stderr)
        self.assertIn("fima serve --read-only-store", out.stderr)
        s = self.start("--read-only-store", db=db)
        client = sl.FimaClient(FIMA, s.ports["stream"], "stream")
        self.addCleanup(client.stop)
        client.wait_results(10, LIMIT)
        self.stop(s)
        self.assertIn("is read-only", s.log_text())
        with open(db, "rb") as f:
            self.assertEqual(f.read(), before)


class KillDuringWrites(ServerCase):
    def test_every_acknowledged_write_survives_kill_9(self):
        db = os.path.join(self.dir, "fima.db")
        s = self.start(db=db)
        sl.Api(s.ports["web"]).setup_admin(code=s.setup_code)
        acked_markers, acked_quality, sent_quality = [], [], []
        stop = threading.Event()
        errors = []

        def writer(kind):
            api = sl.Api(s.ports["web"], timeout=10).setup_admin(code=s.setup_code)
            k = 0
            while not stop.is_set():
                k += 1
                try:
                    if kind == "markers":
                        payload = f"KILL-{k:05d}"
                        status, body = api.post("/api/markers", {"payload": payload, "name": f"n{k}", "note": ""})
                        if status == 201:
                            acked_markers.append(payload)
                        else:
                            errors.append((status, body))
                            return
                    else:
                        q = 10 + k % 86
                        sent_quality.append(q)
                        status, body = api.put("/api/settings", {"web.jpeg_quality": q})
                        if status == 200:
                            acked_quality.append(q)
                        else:
                            errors.append((status, body))
                            return
                except OSError:
                    return  # the server is gone

        threads = [threading.Thread(target=writer, args=(k,), daemon=True) for k in ("markers", "settings")]
        for t in threads:
            t.start()
        self.wait(lambda: len(acked_markers) >= 40 and len(acked_quality) >= 40 or errors, "writes acknowledged")
        os.kill(s.pid, signal.SIGKILL)
        s.proc.wait(LIMIT)
        stop.set()
        for t in threads:
            t.join(LIMIT)
        self.assertEqual(errors, [])
        markers, quality = list(acked_markers), list(acked_quality)

        s2 = self.start(db=db, log_name="restart.log")
        api = sl.Api(s2.ports["web"]).setup_admin(code=s2.setup_code)
        status, body = api.get("/api/markers")
        self.assertEqual(status, 200, body)
        stored = {m["payload"] for m in body["markers"]}
        self.assertEqual([m for m in markers if m not in stored], [], "acknowledged markers lost")
        got = {x["key"]: x["value"] for x in api.get("/api/settings")[1]["settings"]}["web.jpeg_quality"]
        # The last acknowledged value, or one sent after it whose answer the kill cut off.
        last = len(quality) - 1
        self.assertIn(got, sent_quality[last:], f"stored {got}, last acknowledged {quality[-1]}")
        self.assertTrue(api.put("/api/settings", {"web.jpeg_quality": 77})[0] == 200)
        self.stop(s2)
        with sqlite3.connect(f"file:{db}?mode=ro", uri=True) as c:
            self.assertEqual(c.execute("PRAGMA integrity_check").fetchone()[0], "ok")


def read_until_closed(sock, timeout):
    """Reads (and drops) everything until the peer closes; the bytes read, or None if still open."""
    sock.settimeout(timeout)
    total = 0
    try:
        while True:
            data = sock.recv(65536)
            if not data:
                return total
            total += len(data)
    except ConnectionResetError:
        return total
    except socket.timeout:
        return None


class HostileClients(ServerCase):
    """Misbehaving connections on every port while well-behaved clients watch."""

    def test_misbehaving_connections_are_closed_and_the_others_served(self):
        s = self.start()
        api = sl.Api(s.ports["web"]).setup_admin(code=s.setup_code)
        good_stream = sl.FimaClient(FIMA, s.ports["stream"], "good")
        self.addCleanup(good_stream.stop)
        good_stream.wait_results(5, LIMIT)
        poller = sl.ModbusPoller(s.ports["modbus"], "good-poller")
        self.addCleanup(poller.stop)
        viewer = sl.WsViewer(s.ports["web"], api.cookies)
        self.addCleanup(viewer.stop)
        viewer.wait_messages(2, LIMIT)
        port = s.ports

        def raw(p, rcvbuf=None):
            c = socket.socket()
            if rcvbuf:
                c.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, rcvbuf)
            c.connect(("127.0.0.1", p))
            self.addCleanup(c.close)
            return c

        hello = sl.wire.frame(sl.wire.HELLO, 0, sl.wire.hello(1, 1, 0, 0, 0, "hostile"))
        subscribe = sl.wire.frame(sl.wire.SUBSCRIBE, 1, struct.pack("<II", 0, 0x1F))
        # Stream: silent (no HELLO), never reads, half a frame, gone mid-frame.
        stream_silent = raw(port["stream"])
        stream_no_read = raw(port["stream"], rcvbuf=2048)
        stream_no_read.sendall(hello + subscribe)
        stream_half = sl.StreamConnection(port["stream"])
        self.addCleanup(stream_half.close)
        stream_half.hello()
        self.assertEqual(stream_half.receive()[0], sl.wire.HELLO)
        stream_half.sock.sendall(sl.wire.frame(sl.wire.HEARTBEAT, 1, struct.pack("<QQ", 1, 0))[:10])
        raw(port["stream"]).sendall(hello[:9])  # and closed at cleanup: gone mid-frame
        gone = raw(port["stream"])
        gone.sendall(hello[:9])
        gone.close()
        # Modbus: silent, half a request, gone mid-request, never reads its answers.
        mb_silent = raw(port["modbus"])
        mb_half = raw(port["modbus"])
        mb_half.sendall(bytes([0, 1, 0, 0, 0, 6, 1]))
        g = raw(port["modbus"])
        g.sendall(bytes([0, 1, 0, 0]))
        g.close()
        mb_no_read = raw(port["modbus"], rcvbuf=2048)
        mb_no_read.settimeout(1.0)
        request = bytes([0, 1, 0, 0, 0, 6, 1, 4, 0, 0, 0, sl.RESULT_REGISTERS])
        try:  # 5 MB of answers: more than the kernel buffers on both sides hold
            mb_no_read.sendall(request * 30000)
        except OSError:
            pass  # the server stopped reading it, or closed it
        # HTTP: silent, half a request, gone mid-request, a big answer never read; WebSocket
        # viewer that never reads.
        http_silent = raw(port["web"])
        http_half = raw(port["web"])
        http_half.sendall(b"GET /api/auth/state HTTP/1.1\r\nHost: 127.0.0.1\r\n")
        g = raw(port["web"])
        g.sendall(b"POST /api/auth/login HTTP/1.1\r\nContent-Length: 100\r\n\r\n{\"us")
        g.close()
        http_no_read = raw(port["web"], rcvbuf=2048)
        http_no_read.sendall(b"GET /app.js HTTP/1.1\r\nHost: 127.0.0.1\r\n\r\n" * 50)
        ws_no_read = sl.WsViewer(s.ports["web"], api.cookies, read=False, rcvbuf=2048)
        self.addCleanup(ws_no_read.stop)

        # Meanwhile the well-behaved clients are served.
        for _ in range(3):
            r0, p0, v0 = good_stream.snapshot()["results"], poller.snapshot()["reads"], viewer.snapshot()["messages"]
            good_stream.wait_results(r0 + 20, LIMIT)
            self.wait(lambda: poller.snapshot()["reads"] >= p0 + 10, "the good poller reads on")
            viewer.wait_messages(v0 + 2, LIMIT)
            self.assertEqual(api.get("/api/status")[0], 200)

        # Each misbehaving connection is closed by the server at its timeout: stream HELLO 2 s,
        # idle 15 s, write 10 s; Modbus no first request 5 s, idle 60 s, half a request 0.2 s, a
        # stuck answer 1 s; HTTP header 5 s, request 15 s; WebSocket idle 20 s. Reading drains what was sent, then sees the end.
        limit = 120.0
        for name, sock in (("stream: silent", stream_silent), ("stream: never reads", stream_no_read),
                           ("stream: half a frame", stream_half.sock), ("Modbus: half a request", mb_half),
                           ("Modbus: never reads", mb_no_read), ("Modbus: silent", mb_silent),
                           ("HTTP: silent", http_silent), ("HTTP: half a request", http_half),
                           ("HTTP: never reads", http_no_read), ("WebSocket: never reads", ws_no_read.sock)):
            self.assertIsNotNone(read_until_closed(sock, limit), f"{name}: still open after {limit} s")
        self.assertEqual(good_stream.snapshot()["dropped"], 0)
        self.assertIsNone(good_stream.proc.poll(), good_stream.stderr)
        self.assertEqual(poller.snapshot()["n_errors"], 0, poller.snapshot()["errors"])
        v0 = viewer.snapshot()["messages"]
        viewer.wait_messages(v0 + 2, LIMIT)
        self.assertIsNone(viewer.snapshot()["error"])
        poller.stop()
        viewer.stop()
        good_stream.stop()
        self.stop(s)


class SigtermUnderLoad(ServerCase):
    def test_exit_0_within_a_bound_and_the_store_intact(self):
        db = os.path.join(self.dir, "fima.db")
        s = self.start(db=db)
        api = sl.Api(s.ports["web"]).setup_admin(code=s.setup_code)
        load = sl.Load(FIMA, s, subscribers=16, pollers=8, viewers=0)
        self.addCleanup(load.stop)
        viewers = [sl.WsViewer(s.ports["web"], api.cookies) for _ in range(4)]
        for v in viewers:
            self.addCleanup(v.stop)
        load.wait_flowing(LIMIT)
        for v in viewers:
            v.wait_messages(3, LIMIT)
        # A few seconds of load, then the signal with every client attached.
        r0 = load.clients[0].snapshot()["results"]
        load.clients[0].wait_results(r0 + 120, LIMIT)
        processed = api.get("/api/status")[1]["service"]
        took = self.stop(s)
        self.assertLess(took, 30.0)  # about 1 s normally (docs/reliability.md); ASan is slower
        for c in load.clients:
            c.stop()
            self.assertIn("shutting down", c.stderr.lower(), c.stderr)
            self.assertEqual(c.snapshot()["dropped"], 0)
        load.stop()
        with sqlite3.connect(f"file:{db}?mode=ro", uri=True) as c:
            self.assertEqual(c.execute("PRAGMA integrity_check").fetchone()[0], "ok")
            counters = dict(c.execute("SELECT name, value FROM counters"))
        self.assertGreaterEqual(counters.get("frames", 0), processed["reads"] + processed["no_reads"])
        self.assertEqual(sl.problem_lines(s.log_text()), [])


class SigtermDrains(ServerCase):
    """SIGTERM with 32 subscribers (every stream slot) under load: each gets every result published
    before the stop, then ShuttingDown: its last sequence is the last one the service published."""

    def test_every_subscriber_ends_on_the_last_result(self):
        s = self.start()
        load = sl.Load(FIMA, s, subscribers=32, pollers=8, viewers=0, slow=False)
        self.addCleanup(load.stop)
        load.wait_flowing(LIMIT)
        r0 = load.clients[0].snapshot()["results"]
        load.clients[0].wait_results(r0 + 120, LIMIT)
        took = self.stop(s)
        self.assertLess(took, 30.0)
        said = [line for line in s.log_text().splitlines() if "the last result published: #" in line]
        self.assertEqual(len(said), 1, s.log_text()[-3000:])
        last = int(said[0].rsplit("#", 1)[1])
        ended = []
        for c in load.clients:
            c.stop()
            snap = c.snapshot()
            ended.append(snap["last"])
            self.assertIn("shutting down", c.stderr.lower(), f"{c.name}: {c.stderr}")
            self.assertEqual(snap["out_of_order"], 0, c.name)
            self.assertEqual(snap["bad_lines"], [], c.name)
        self.assertEqual(ended, [last] * len(load.clients),
                         f"the last sequence each subscriber got; the service published #{last} last")
        self.assertEqual(sl.problem_lines(s.log_text()), [])


def modbus_skipped_frames(c):
    """Registers 77-78 (map version 2): frames skipped as corrupt since start, high word first."""
    rr = c.read_input_registers(77, 2, slave=1)
    if rr.isError():
        raise AssertionError(f"Modbus read of 77-78: {rr}")
    return (rr.registers[0] << 16) | rr.registers[1]


def stream_skipped_frames(port):
    """skipped_frames of the next RESULT's counters group (docs/protocol.md §4.3: its last field)."""
    conn = sl.StreamConnection(port)
    try:
        conn.hello()
        conn.subscribe(groups=0x10)  # the counters group only
        while True:
            mtype, payload = conn.receive()
            if mtype == sl.wire.RESULT:
                assert len(payload) == 28 + 44, len(payload)
                return struct.unpack_from("<I", payload, 28 + 40)[0]
    finally:
        conn.close()


def camera_events(api, level="info"):
    status, body = api.get(f"/api/events?source=camera&level={level}&limit=500")
    if status != 200:
        raise AssertionError(f"GET /api/events: {status} {body}")
    return [e["message"] for e in body["events"]]


def replace_file(path, data):
    """Writes path whole or not at all (the replay never reads half a file)."""
    tmp = os.path.join(os.path.dirname(path), "." + os.path.basename(path) + ".tmp")
    with open(tmp, "wb") as f:
        f.write(data)
    os.replace(tmp, path)


def simulate(folder, frames=12):
    subprocess.run([FIMA, "simulate", "--out-dir", folder, "--frames", str(frames)], check=True,
                   capture_output=True)
    images = sorted(f for f in os.listdir(folder) if f.endswith(".png"))
    good = {}
    for name in images:
        with open(os.path.join(folder, name), "rb") as f:
            good[name] = f.read()
    return images, good


class ReplayEmpties(ServerCase):
    """Issue 20 item 1: a --loop replay whose files go (the folder stays) ended for good, Modbus
    "ready, no fault" with the sequence frozen, the watchdog pinging; the files back, nothing."""

    def test_the_images_removed_and_put_back(self):
        replay = os.path.join(self.dir, "replay")
        images, good = simulate(replay)
        s = self.start("--loop", camera=replay)
        api = sl.Api(s.ports["web"]).setup_admin(code=s.setup_code)
        mb = modbus_client(s.ports["modbus"])
        self.addCleanup(mb.close)
        client = sl.FimaClient(FIMA, s.ports["stream"], "stream")
        self.addCleanup(client.stop)
        client.wait_results(5, LIMIT)
        self.wait(lambda: status_word(mb) & READY and status_word(mb) & POSE_VALID and not status_word(mb) & FAULT,
                  "Modbus: ready, a pose, no fault")

        t0 = time.monotonic()
        for name in images:
            os.remove(os.path.join(replay, name))
        self.wait(lambda: status_word(mb) & FAULT and not status_word(mb) & READY, "Modbus: fault bit, not ready")
        took = time.monotonic() - t0
        word = status_word(mb)
        self.assertFalse(word & POSE_VALID, f"a pose shown from a camera that delivers nothing: {word:#x}")
        self.assertFalse(word & FINISHED, hex(word))
        service = api.get("/api/status")[1]["service"]
        self.assertFalse(service["camera_ok"])
        self.assertEqual(service["camera_state"], "lost")
        self.assertTrue(service["camera_problem"], service)
        self.assertEqual(service["skipped_frames"], 0, "files gone are a lost camera, not corrupt frames")
        self.wait(lambda: any(" lost: " in m and "is gone from" in m for m in camera_events(api, "error")),
                  "an error event: the camera lost, the image gone")
        # Retried every second, and still nothing: the fault stays, the sequence does not move.
        seq = modbus_sequence(mb)
        time.sleep(2.5)
        self.assertTrue(status_word(mb) & FAULT)
        self.assertEqual(modbus_sequence(mb), seq)
        self.assertEqual(len([m for m in camera_events(api, "error") if " lost: " in m]), 1,
                         "one error event for one loss, not one a retry")
        self.assertIsNone(client.proc.poll(), f"the subscriber ended: {client.stderr}")
        held = client.snapshot()["results"]

        t1 = time.monotonic()
        for name in images:
            replace_file(os.path.join(replay, name), good[name])
        self.wait(lambda: status_word(mb) & READY and not status_word(mb) & FAULT, "Modbus: ready, fault cleared")
        back = time.monotonic() - t1
        client.wait_results(held + 10, LIMIT)  # the same subscriber gets results again
        self.wait(lambda: modbus_sequence(mb) > seq, "Modbus: the sequence moves again")
        self.wait(lambda: status_word(mb) & POSE_VALID, "Modbus: poses again")
        service = api.get("/api/status")[1]["service"]
        self.assertTrue(service["camera_ok"])
        self.assertEqual(service["camera_state"], "reading")
        self.assertIsNone(service["camera_problem"])
        self.assertTrue(any("is back" in m for m in camera_events(api)))
        self.assertEqual(client.snapshot()["dropped"], 0)
        print(f"\nReplayEmpties: fault {took:.2f} s after the removal, ready {back:.2f} s after the files came back",
              file=sys.stderr)
        self.stop(s)


class ReplayFinishes(ServerCase):
    """A replay without --loop at its end: "finished", on purpose and visible, not "ready" for ever."""

    def test_the_end_of_a_replay_is_a_finished_state(self):
        replay = os.path.join(self.dir, "replay")
        simulate(replay, frames=12)
        s = self.start(camera=replay)
        api = sl.Api(s.ports["web"]).setup_admin(code=s.setup_code)
        mb = modbus_client(s.ports["modbus"])
        self.addCleanup(mb.close)
        self.wait(lambda: status_word(mb) & FINISHED, "Modbus: the finished bit")
        word = status_word(mb)
        self.assertFalse(word & READY, hex(word))
        self.assertFalse(word & FAULT, f"a replay's end is no fault: {word:#x}")
        self.assertFalse(word & POSE_VALID, hex(word))
        service = api.get("/api/status")[1]["service"]
        self.assertEqual(service["camera_state"], "finished")
        self.assertFalse(service["camera_ok"])
        self.assertIsNone(service["camera_problem"])
        self.wait(lambda: (lambda v: v["reads"] + v["no_reads"])(api.get("/api/status")[1]["service"]) == 12,
                  "status: every frame of the replay has its result")
        self.wait(lambda: modbus_sequence(mb) == 11, "Modbus: the last result's number (11) stays")
        self.assertTrue(any("end of the replay: no more results" in m for m in camera_events(api)))
        # Held (the capture loop goes on without a camera), and the listeners serve.
        time.sleep(2.0)
        self.assertEqual(status_word(mb) & (READY | FAULT | FINISHED), FINISHED)
        self.assertEqual(api.get("/api/status")[1]["service"]["camera_state"], "finished")
        client = sl.FimaClient(FIMA, s.ports["stream"], "late")
        self.addCleanup(client.stop)
        time.sleep(1.5)
        self.assertIsNone(client.proc.poll(), f"a new subscriber is refused: {client.stderr}")
        self.assertEqual(client.snapshot()["results"], 0)
        client.stop()
        self.stop(s)


def stream_validity(payload):
    """RESULT's flags and, where present, its validity group (group bit 5, docs/protocol.md §4.3):
    (flags, {status, corners, sd_mm, sd_deg, dock_sd, image_white, image_noise} or None)."""
    flags, read_by, groups = struct.unpack_from("<HBB", payload, 16)
    at = 28
    if groups & 0x01:  # identity: mask, two ids, payload
        n, = struct.unpack_from("<H", payload, at + 9)
        at += 11 + n
    at += 48 if groups & 0x02 else 0
    at += 24 if groups & 0x04 else 0
    at += 16 if groups & 0x08 else 0
    at += 44 if groups & 0x10 else 0
    if not groups & 0x20:
        return flags, None
    status, corners = struct.unpack_from("<BB", payload, at)
    v = struct.unpack_from("<11d", payload, at + 2)
    return flags, {"status": status, "corners": corners, "sd_mm": v[0:3], "sd_deg": v[3:6], "dock_sd": v[6:9],
                   "image_white": v[9], "image_noise": v[10]}


def receive_until(conn, pick, timeout):
    """The first non-None pick(type, payload) of the frames conn receives within timeout, else None."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        got = pick(*conn.receive())
        if got is not None:
            return got
    return None


class DarkCamera(ServerCase):
    """Issue 21: frames too dark for valid poses raise the degraded-image alarm on every interface,
    and good frames clear it; the validity group says why each pose is (not) valid."""

    def test_a_dead_fill_light_is_a_degraded_image_and_light_again_clears_it(self):
        dark = os.path.join(self.dir, "replay")
        good = os.path.join(self.dir, "good")
        subprocess.run([FIMA, "simulate", "--out-dir", dark, "--frames", "12", "--light", "0"], check=True,
                       capture_output=True)
        subprocess.run([FIMA, "simulate", "--out-dir", good, "--frames", "12"], check=True, capture_output=True)
        s = self.start("--loop", camera=dark)
        api = sl.Api(s.ports["web"]).setup_admin(code=s.setup_code)
        mb = modbus_client(s.ports["modbus"])
        self.addCleanup(mb.close)
        self.wait(lambda: status_word(mb) & IMAGE_DEGRADED, "Modbus: the image-degraded bit")
        word = status_word(mb)
        self.assertTrue(word & FAULT, hex(word))
        self.assertTrue(word & READY, f"the camera delivers: {word:#x}")
        self.assertFalse(word & POSE_VALID, hex(word))
        regs = mb.read_input_registers(0, 92, slave=1).registers
        self.assertGreaterEqual(regs[1], 3)  # map version: 79-91 are there
        self.assertLess(regs[90], 40, "register 90: the frame's white")
        self.assertEqual(regs[79], 255, "nothing read: no pose attempted")
        service = api.get("/api/status")[1]["service"]
        self.assertTrue(service["image_degraded"], service)
        self.assertIn("too dark", service["image_problem"])
        self.assertTrue(any("image degraded" in m for m in camera_events(api, "warning")))
        # The stream: a subscriber with a long interval gets heartbeats between its results, with the
        # reader's state (ready | fault | image degraded).
        conn = sl.StreamConnection(s.ports["stream"])
        self.addCleanup(conn.close)
        conn.hello()
        mtype, hello = conn.receive()
        self.assertEqual(mtype, sl.wire.HELLO)
        self.assertTrue(struct.unpack_from("<I", hello, 2)[0] & 0x08, "capability bit 3: validity")
        conn.subscribe(groups=0x3F, min_interval_ms=3_600_000)
        state = receive_until(conn, lambda t, p: struct.unpack_from("<H", p, 16)[0]
                              if t == sl.wire.HEARTBEAT and len(p) >= 18 else None, LIMIT)
        self.assertEqual(state, 0x01 | 0x02 | 0x08, f"HEARTBEAT reader state {state}")
        conn.close()

        # Light again: the same folder, good frames. The alarm falls after 2 s of them.
        os.rename(dark, dark + ".dark")
        os.rename(good, dark)
        self.wait(lambda: not status_word(mb) & IMAGE_DEGRADED and status_word(mb) & POSE_VALID,
                  "Modbus: poses again, the image-degraded bit cleared")
        self.wait(lambda: not status_word(mb) & FAULT, "Modbus: fault cleared")
        self.assertFalse(api.get("/api/status")[1]["service"]["image_degraded"])
        self.assertTrue(any("image good again" in m for m in camera_events(api)))
        regs = mb.read_input_registers(0, 92, slave=1).registers
        self.assertGreater(regs[90], 60)
        # The validity group of a valid pose: status 0, its corners, small deviations.
        conn = sl.StreamConnection(s.ports["stream"])
        self.addCleanup(conn.close)
        conn.hello()
        conn.receive()
        conn.subscribe(groups=0x3F)

        def valid_pose(mtype, payload):
            if mtype != sl.wire.RESULT:
                return None
            flags, v = stream_validity(payload)
            return v if flags & 0x02 else None

        validity = receive_until(conn, valid_pose, LIMIT)
        self.assertIsNotNone(validity)
        self.assertEqual(validity["status"], 0)
        self.assertEqual(validity["corners"], 16)
        self.assertTrue(all(0 < x < 0.75 for x in validity["sd_mm"]), validity)
        self.assertTrue(all(0 < x < 0.75 for x in validity["sd_deg"]), validity)
        self.assertGreater(validity["image_white"], 60)
        conn.close()
        self.stop(s)


class PoseRule(ServerCase):
    """Issue 21: the validity rule is a setting; set through the HTTP API it applies from the next
    frame, and the Modbus block says why a pose is refused."""

    def test_a_tighter_rule_refuses_the_pose_live_and_its_default_restores_it(self):
        replay = os.path.join(self.dir, "replay")
        simulate(replay, frames=12)
        s = self.start("--loop", camera=replay)
        api = sl.Api(s.ports["web"]).setup_admin(code=s.setup_code)
        mb = modbus_client(s.ports["modbus"])
        self.addCleanup(mb.close)
        self.wait(lambda: status_word(mb) & POSE_VALID, "Modbus: a valid pose")
        regs = mb.read_input_registers(0, 92, slave=1).registers
        self.assertEqual(regs[79], 0)
        self.assertGreater(max(regs[84:87]), 0, "the rotation's deviations")
        # Tighter than this camera's poses can be: refused as uncertain, with their deviations.
        status, body = api.put("/api/settings", {"pose.max_rotation_sd_deg": 0.01})
        self.assertEqual(status, 200, body)
        self.wait(lambda: mb.read_input_registers(0, 92, slave=1).registers[79] == 6, "register 79: uncertain")
        regs = mb.read_input_registers(0, 92, slave=1).registers
        self.assertFalse(regs[0] & POSE_VALID, hex(regs[0]))
        self.assertEqual(regs[10:22], [0] * 12, "the pose registers of a refused pose read 0")
        self.assertGreater(max(regs[84:87]), 10, "its rotation deviations are there, above 0.01 deg")
        # Out of its range: refused, nothing changed.
        status, body = api.put("/api/settings", {"pose.min_corners": 3})
        self.assertEqual(status, 400, body)
        self.assertIn("an integer from 4 to 16", body["error"])
        # Back to the default: valid again.
        status, _ = api.request("DELETE", "/api/settings/pose.max_rotation_sd_deg")
        self.assertEqual(status, 200)
        self.wait(lambda: status_word(mb) & POSE_VALID, "Modbus: valid again")
        self.stop(s)


class LiveRegistry(ServerCase):
    """A marker added or removed with `fima config` (another process) while `fima serve` runs is
    in the reader's registry within a poll (about a second), without a restart."""

    def test_markers_changed_by_fima_config_are_read_without_a_restart(self):
        s = self.start()
        db = s.db
        self.wait(lambda: "ids+registry read with 0 registered payloads" in s.log_text(), "the registry loaded")
        for payload in ("BAY-7", "BAY-8"):
            out = subprocess.run([FIMA, "config", "markers", "add", payload, "--db", db], capture_output=True,
                                 text=True)
            self.assertEqual(out.returncode, 0, out.stdout + out.stderr)
        self.wait(lambda: "ids+registry read with 2 registered payloads" in s.log_text(), "both markers read")
        # A setting changed elsewhere is no registry change: no reload.
        loads = s.log_text().count("ids+registry read with")
        self.config_set(db, "camera.fps", 30)
        time.sleep(2.5)
        self.assertEqual(s.log_text().count("ids+registry read with"), loads, s.log_text()[-2000:])
        out = subprocess.run([FIMA, "config", "markers", "remove", "BAY-7", "--db", db], capture_output=True,
                             text=True)
        self.assertEqual(out.returncode, 0, out.stdout + out.stderr)
        self.wait(lambda: "ids+registry read with 1 registered payloads" in s.log_text(), "the removal read")
        self.stop(s)


class CorruptFrames(ServerCase):
    """Issue 20 item 4: corrupt or truncated frames were skipped with no trace."""

    def test_skipped_frames_are_counted_named_and_a_replay_of_nothing_is_lost(self):
        replay = os.path.join(self.dir, "replay")
        images, good = simulate(replay, frames=12)
        garbage, truncated = images[3], images[7]
        replace_file(os.path.join(replay, garbage), b"this is not a PNG at all")
        replace_file(os.path.join(replay, truncated), good[truncated][:len(good[truncated]) // 2])
        s = self.start("--loop", camera=replay)
        api = sl.Api(s.ports["web"]).setup_admin(code=s.setup_code)
        mb = modbus_client(s.ports["modbus"])
        self.addCleanup(mb.close)

        def service():
            return api.get("/api/status")[1]["service"]

        # Two a pass (12 frames at 60 fps), counted on every interface; the camera reads on.
        self.wait(lambda: service()["skipped_frames"] >= 6, "status: skipped_frames counts")
        self.wait(lambda: modbus_skipped_frames(mb) >= 6, "Modbus 77-78: skipped frames")
        self.assertGreaterEqual(stream_skipped_frames(s.ports["stream"]), 6)
        word = status_word(mb)
        self.assertTrue(word & READY and not word & FAULT, f"a few corrupt frames are no fault: {word:#x}")
        self.wait(lambda: truncated in (service()["last_skipped"] or {}).get("what", ""),
                  "status: last_skipped names the truncated file")
        last = service()["last_skipped"]
        self.assertIn("does not decode", last["what"])
        self.assertGreater(last["time_ms"], 0)
        warnings = [m for m in camera_events(api, "warning") if "skipped" in m]
        self.assertTrue(warnings, "no warning event for a skipped frame")
        first = warnings[-1]  # newest first
        self.assertIn(garbage, first)
        self.assertIn("not a PNG, JPEG", first)  # why
        # Rate-limited: one at once, then at most one every 10 s, however many frames.
        start_count = service()["skipped_frames"]
        time.sleep(3.0)
        self.assertGreaterEqual(service()["skipped_frames"], start_count + 6)
        warnings = [m for m in camera_events(api, "warning") if "skipped" in m]
        elapsed = time.monotonic() - s.started
        self.assertLessEqual(len(warnings), 1 + int(elapsed / 10) + 1, warnings)

        counted = service()["skipped_frames"]
        # Every image corrupt: a replay that yields nothing is a lost camera.
        t0 = time.monotonic()
        for name in images:
            replace_file(os.path.join(replay, name), b"corrupt")
        self.wait(lambda: status_word(mb) & FAULT and not status_word(mb) & READY, "Modbus: fault, not ready")
        lost = time.monotonic() - t0
        self.assertEqual(service()["camera_state"], "lost")
        self.assertIn("no frame of", service()["camera_problem"])
        self.wait(lambda: any(" lost: no frame of" in m for m in camera_events(api, "error")),
                  "an error event: nothing of the replay can be read")

        # Repaired: reading again, and the count stops.
        t1 = time.monotonic()
        for name in images:
            replace_file(os.path.join(replay, name), good[name])
        self.wait(lambda: status_word(mb) & READY and not status_word(mb) & FAULT, "Modbus: ready again")
        back = time.monotonic() - t1
        self.wait(lambda: status_word(mb) & POSE_VALID, "Modbus: poses again")
        settled = service()["skipped_frames"]
        time.sleep(1.5)
        self.assertEqual(service()["skipped_frames"], settled)
        self.assertEqual(modbus_skipped_frames(mb), settled)
        self.assertEqual(service()["camera_state"], "reading")
        print(f"\nCorruptFrames: {counted} frames skipped in {elapsed:.1f} s, {len(warnings)} warning events; every "
              f"image corrupt: fault in {lost:.2f} s; repaired: ready in {back:.2f} s", file=sys.stderr)
        self.stop(s)
        # The store's counters keep them too (written at the stop), and the status line says them.
        with sqlite3.connect(f"file:{s.db}?mode=ro", uri=True) as db:
            row = db.execute("SELECT value FROM counters WHERE name = 'skipped_frames'").fetchone()
        self.assertIsNotNone(row, "no skipped_frames in the store's counters")
        self.assertEqual(row[0], settled)
        self.assertIn("camera skipped", s.log_text())


def fill_disk(path):
    """Fills the file system holding path (a new file) to its last byte."""
    fd = os.open(path, os.O_WRONLY | os.O_CREAT, 0o600)
    try:
        for size in (1 << 16, 512, 1):
            try:
                while os.write(fd, b"\0" * size) > 0:
                    pass
            except OSError:
                pass
    finally:
        os.close(fd)


def store_state(api):
    status, body = api.get("/api/status")
    if status != 200:
        raise AssertionError(f"GET /api/status: {status} {body}")
    return body["service"]["store"]


class StoreRemoved(ServerCase):
    """The store's file removed (rm) or replaced (mv backup.db fima.db) under the running server:
    found within a second or at the next write (device and inode of the path against the file
    opened), the fault bit and an error event, every later change refused (it would be lost at the
    next start), reads, poses and logins go on; after the restart nothing acknowledged is missing."""

    def serve(self):
        db = os.path.join(self.dir, "fima.db")
        s = self.start(db=db)
        api = sl.Api(s.ports["web"]).setup_admin(code=s.setup_code)
        mb = modbus_client(s.ports["modbus"])
        self.addCleanup(mb.close)
        self.wait(lambda: status_word(mb) & READY and not status_word(mb) & FAULT, "Modbus: ready, no fault")
        self.assertEqual(api.put("/api/settings", {"web.jpeg_quality": 40})[0], 200)
        self.assertEqual(api.post("/api/markers", {"payload": "ST-KEPT", "name": "kept"})[0], 201)
        self.assertTrue(store_state(api)["ok"])
        return s, api, mb, db

    def check_refused(self, s, api, mb, what):
        t0 = time.monotonic()
        self.wait(lambda: status_word(mb) & FAULT, "Modbus: the fault bit (the store file gone)")
        print(f"\nStoreRemoved: the file {what}: the fault bit {time.monotonic() - t0:.1f} s later", file=sys.stderr)
        state = store_state(api)
        self.assertEqual((state["state"], state["ok"]), ("file_gone", False), state)
        self.assertIn("restart the reader", state["problem"])
        self.wait(lambda: "[error] store: " in s.log_text() and "removed or replaced" in s.log_text(),
                  "an error event in the log")
        for status, body in (api.put("/api/settings", {"web.jpeg_quality": 41}),
                             api.post("/api/markers", {"payload": "ST-LOST", "name": "lost"})):
            self.assertEqual(status, 500, body)
            self.assertEqual(body["error"], "the store failed: its file was removed or replaced under the running "
                             "reader (restart the reader); nothing of this change was saved; see the event log")
        # Reads, poses and a new login go on.
        got = {x["key"]: x["value"] for x in api.get("/api/settings")[1]["settings"]}
        self.assertEqual(got["web.jpeg_quality"], 40)
        seq = modbus_sequence(mb)
        self.wait(lambda: modbus_sequence(mb) > seq + 5, "Modbus: results go on")
        other = sl.Api(s.ports["web"]).setup_admin()
        self.assertEqual(other.get("/api/markers")[0], 200)
        self.assertTrue(status_word(mb) & FAULT)

    def test_the_file_removed(self):
        s, api, mb, db = self.serve()
        os.remove(db)
        self.check_refused(s, api, mb, "removed")
        self.stop(s)
        # The file is gone for good (whoever removed it meant it): the restart makes a new store,
        # and none of the changes refused meanwhile is in it.
        s2 = self.start(db=db, log_name="restart.log")
        api2 = sl.Api(s2.ports["web"]).setup_admin(code=s2.setup_code)
        self.assertEqual(api2.get("/api/markers")[1]["markers"], [])
        self.stop(s2)

    def test_the_file_replaced_by_a_backup(self):
        s, api, mb, db = self.serve()
        backup = os.path.join(self.dir, "backup.db")
        out = subprocess.run([FIMA, "config", "backup", backup, "--db", db], capture_output=True, text=True)
        self.assertEqual(out.returncode, 0, out.stdout + out.stderr)
        # Acknowledged after the backup: the operator's restore below drops it, as it must.
        self.assertEqual(api.post("/api/markers", {"payload": "ST-AFTER-BACKUP"})[0], 201)
        os.replace(backup, db)
        self.check_refused(s, api, mb, "replaced")
        self.assertEqual(os.path.getsize(db + "-wal"), 0, "the replaced file's WAL emptied into it")
        self.stop(s)
        with sqlite3.connect(f"file:{db}?mode=ro", uri=True) as c:
            self.assertEqual(c.execute("PRAGMA integrity_check").fetchone()[0], "ok")
        # The restart serves the backup whole: its accounts (no setup), settings and markers;
        # nothing refused after the swap is in it.
        s2 = self.start(db=db, log_name="restart.log")
        api2 = sl.Api(s2.ports["web"]).setup_admin()
        self.assertEqual({m["payload"] for m in api2.get("/api/markers")[1]["markers"]}, {"ST-KEPT"})
        got = {x["key"]: x["value"] for x in api2.get("/api/settings")[1]["settings"]}
        self.assertEqual(got["web.jpeg_quality"], 40)
        self.assertEqual(api2.put("/api/settings", {"web.jpeg_quality": 43})[0], 200)
        mb2 = modbus_client(s2.ports["modbus"])
        self.addCleanup(mb2.close)
        self.wait(lambda: status_word(mb2) & READY and not status_word(mb2) & FAULT, "Modbus: no fault after restart")
        self.stop(s2)


class FullDiskAtStart(ServerCase):
    """An existing store on a full disk at start-up (SQLite cannot make its -shm): the server
    starts anyway, reads the store, serves Modbus (fault bit), the stream and the web UI, says
    "disk_full" in /api/status and the log, refuses changes, and recovers when room returns."""

    def test_it_starts_degraded_and_recovers_when_room_returns(self):
        disk = os.path.join(self.dir, "disk")
        ok, why = try_mount_tmpfs(disk, "8m")
        if not ok:
            self.skipTest(f"cannot mount a tmpfs ({why}): needs root (CI runs as root)")
        self.addCleanup(lambda: subprocess.run(["umount", "-l", disk], capture_output=True))
        db = os.path.join(disk, "fima.db")
        s = self.start(db=db)
        api = sl.Api(s.ports["web"]).setup_admin(code=s.setup_code)
        self.assertEqual(api.put("/api/settings", {"web.jpeg_quality": 40})[0], 200)
        self.assertEqual(api.post("/api/markers", {"payload": "ST-FULL"})[0], 201)
        self.stop(s)
        self.assertFalse(os.path.exists(db + "-shm"), "a clean stop removes the -shm")
        filler = os.path.join(disk, "filler")
        fill_disk(filler)

        t0 = time.monotonic()
        s2 = self.start(db=db, log_name="full.log")
        started = time.monotonic() - t0
        mb = modbus_client(s2.ports["modbus"])
        self.addCleanup(mb.close)
        self.wait(lambda: status_word(mb) & FAULT, "Modbus: the fault bit")
        self.wait(lambda: status_word(mb) & READY and status_word(mb) & POSE_VALID, "Modbus: ready, poses")
        client = sl.FimaClient(FIMA, s2.ports["stream"], "stream")
        self.addCleanup(client.stop)
        client.wait_results(5, LIMIT)
        log = s2.log_text()
        self.assertRegex(log, r"\[error\] store: .*the disk holding the store is full")
        api2 = sl.Api(s2.ports["web"]).setup_admin()  # a login while the store cannot keep it
        state = store_state(api2)
        self.assertEqual((state["state"], state["ok"]), ("disk_full", False), state)
        self.assertIn("free space", state["problem"])
        got = {x["key"]: x["value"] for x in api2.get("/api/settings")[1]["settings"]}
        self.assertEqual(got["web.jpeg_quality"], 40)  # the store is read
        self.assertEqual([m["payload"] for m in api2.get("/api/markers")[1]["markers"]], ["ST-FULL"])
        status, body = api2.put("/api/settings", {"web.jpeg_quality": 41})
        self.assertEqual(status, 500, body)
        self.assertEqual(body["error"], "the store failed: the disk holding it is full (free space); nothing of "
                         "this change was saved; see the event log")

        os.remove(filler)
        t1 = time.monotonic()
        self.wait(lambda: store_state(api2)["ok"], "status: the store ok again")
        self.wait(lambda: not status_word(mb) & FAULT, "Modbus: the fault bit cleared")
        recovered = time.monotonic() - t1
        self.assertEqual(api2.put("/api/settings", {"web.jpeg_quality": 42})[0], 200)
        self.assertIn("the store is writable again", s2.log_text())
        self.assertEqual(client.snapshot()["dropped"], 0)
        print(f"\nFullDiskAtStart: serving {started:.1f} s after the start on the full disk; "
              f"writable again {recovered:.1f} s after the room returned", file=sys.stderr)
        self.stop(s2)
        with sqlite3.connect(f"file:{db}?mode=ro", uri=True) as c:
            self.assertEqual(c.execute("PRAGMA integrity_check").fetchone()[0], "ok")
            self.assertEqual(dict(c.execute("SELECT key, value FROM settings"))["web.jpeg_quality"], "42")

def camera_block(c, unit):
    """Camera `unit`'s status word, sequence, ids and payload, as a PLC addressing it reads them."""
    rr = c.read_input_registers(0, 66, slave=unit)
    if rr.isError():
        raise AssertionError(f"Modbus read of unit {unit}: {rr}")
    regs = rr.registers
    raw = b"".join(r.to_bytes(2, "big") for r in regs[34:66])[:regs[33]]
    return {"status": regs[0], "sequence": (regs[2] << 16) | regs[3], "ids": (regs[30], regs[31]),
            "payload": raw.decode("utf-8")}


def marker_ids(payload, count=2023):
    """The pattern's two ArUco ids (docs/marker-spec.md): CRC32 of the payload mod K and K-1."""
    n = zlib.crc32(payload.encode("utf-8"))
    return n % count, n % (count - 1)


def v1_identities(port, count):
    """(sequence, payload) of `count` RESULTs as a version 1 client (one from before several cameras)
    receives them: its HELLO says 1-1, its SUBSCRIBE has no cameras field."""
    conn = sl.StreamConnection(port)
    try:
        conn.hello()
        mtype, payload = conn.receive()
        if mtype != sl.wire.HELLO or len(payload) != 15 + payload[14]:  # no camera list after the name
            raise AssertionError(f"not a version 1 HELLO: type {mtype}, {payload.hex()}")
        conn.subscribe(groups=0x01)
        got = []
        while len(got) < count:
            mtype, payload = conn.receive()
            if mtype != sl.wire.RESULT:
                continue
            seq, groups = struct.unpack_from("<I", payload, 0)[0], payload[19]
            if not groups & 0x01:
                raise AssertionError("no identity group")
            (length,) = struct.unpack_from("<H", payload, 28 + 9)
            end = 28 + 11 + length
            got.append((seq, payload[28 + 11:end].decode("utf-8")))
            if len(payload) != end:
                raise AssertionError(f"a version 1 RESULT with {len(payload) - end} bytes after its groups")
        return got
    finally:
        conn.close()


class TwoCameras(ServerCase):
    """Issue 24: two replayed cameras with their own payloads on one reader. Modbus unit id k is
    camera k (any other, camera 1); the stream's version 2 names each result's camera, a version 1
    client gets camera 1's; one camera unplugged (its replay folder gone) faults that camera only."""

    def test_each_camera_on_its_unit_id_and_stream_and_one_unplugged(self):
        front, rear = os.path.join(self.dir, "front"), os.path.join(self.dir, "rear")
        for folder, args in ((front, ["--payload", "BAY-A"]),
                             (rear, ["--payload", "BAY-B", "--offset-mm", "-30,5", "--yaw-deg", "-15"])):
            subprocess.run([FIMA, "simulate", "--out-dir", folder, "--frames", "12", *args], check=True,
                           capture_output=True)
        s = self.start("--loop", "--camera", "front=" + front, "--camera", "rear=" + rear)
        mb = modbus_client(s.ports["modbus"])
        self.addCleanup(mb.close)
        want = {1: "BAY-A", 2: "BAY-B"}
        for unit, payload in want.items():
            self.wait(lambda unit=unit: camera_block(mb, unit)["status"] & POSE_VALID, f"unit {unit}: a valid pose")
            block = camera_block(mb, unit)
            self.assertEqual(block["payload"], payload, f"unit {unit}")
            self.assertEqual(block["ids"], marker_ids(payload), f"unit {unit}")
            self.assertFalse(block["status"] & FAULT, hex(block["status"]))
        for other in (0, 7, 255):  # a PLC's default unit id: camera 1, as a reader of one camera answers
            self.assertEqual(camera_block(mb, other)["payload"], "BAY-A", f"unit {other}")
        # mbpoll, Debian's Modbus client, addressing camera 2: the payload's first bytes.
        out = subprocess.run(["mbpoll", "-m", "tcp", "-p", str(s.ports["modbus"]), "-a", "2", "-t", "3", "-r", "34",
                              "-c", "2", "-1", "-0", "127.0.0.1"], capture_output=True, text=True, timeout=30)
        self.assertEqual(out.returncode, 0, out.stdout + out.stderr)
        words = [int(line.split(":")[1]) for line in out.stdout.splitlines() if line.startswith("[3")]
        self.assertEqual(b"".join(w.to_bytes(2, "big") for w in words), b"BAY-", out.stdout)

        # The stream, version 2: both cameras, each named, each in its own order.
        out = subprocess.run([FIMA, "client", f"127.0.0.1:{s.ports['stream']}", "--json", "--count", "40"],
                             capture_output=True, text=True, timeout=60)
        self.assertEqual(out.returncode, 0, out.stderr)
        results = [json.loads(line) for line in out.stdout.splitlines()]
        last = {}
        for r in results:
            self.assertEqual(r["camera_name"], {1: "front", 2: "rear"}[r["camera"]], r)
            self.assertEqual(r["payload"], want[r["camera"]], r)
            self.assertGreater(r["sequence"], last.get(r["camera"], -1), "each camera's results in order")
            last[r["camera"]] = r["sequence"]
        self.assertEqual(set(last), {1, 2}, "both cameras' results")
        out = subprocess.run([FIMA, "client", f"127.0.0.1:{s.ports['stream']}", "--json", "--count", "10",
                              "--camera", "2"], capture_output=True, text=True, timeout=60)
        self.assertEqual(out.returncode, 0, out.stderr)
        self.assertEqual({(json.loads(line)["camera"], json.loads(line)["payload"]) for line in out.stdout.splitlines()},
                         {(2, "BAY-B")})
        # A version 1 client: camera 1's results, and RESULTs exactly as before version 2.
        got = v1_identities(s.ports["stream"], 10)
        self.assertEqual({p for _, p in got}, {"BAY-A"})
        self.assertEqual([q for q, _ in got], sorted(q for q, _ in got))

        # Camera 2 unplugged: its fault, and camera 1 reads on.
        away = rear + ".away"
        os.rename(rear, away)
        self.wait(lambda: camera_block(mb, 2)["status"] & FAULT and not camera_block(mb, 2)["status"] & READY,
                  "unit 2: fault, not ready")
        self.assertFalse(camera_block(mb, 2)["status"] & POSE_VALID, "no pose shown from a camera that is gone")
        first = camera_block(mb, 1)
        self.assertTrue(first["status"] & READY and not first["status"] & FAULT, hex(first["status"]))
        self.wait(lambda: camera_block(mb, 1)["sequence"] > first["sequence"] + 10, "camera 1's sequence moves on")
        api = sl.Api(s.ports["web"]).setup_admin(code=s.setup_code)
        cameras = api.get("/api/status")[1]["service"]["cameras"]
        self.assertEqual([(c["number"], c["name"], c["camera_ok"], c["fault"]) for c in cameras],
                         [(1, "front", True, False), (2, "rear", False, True)])
        self.assertIn("camera 2: ", s.log_text(), "the log names the camera")
        # Back: camera 2 reads again.
        os.rename(away, rear)
        self.wait(lambda: camera_block(mb, 2)["status"] & READY and not camera_block(mb, 2)["status"] & FAULT,
                  "unit 2: ready again")
        self.stop(s)


def main():
    global FIMA
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--fima", required=True, help="the fima program under test")
    args, rest = parser.parse_known_args()
    FIMA = os.path.abspath(args.fima)
    try:
        from pymodbus.client import ModbusTcpClient  # noqa: F401
    except ImportError as e:
        print(f"faults_e2e: python3-pymodbus is missing or broken ({e}); packaging/install-deps.sh installs it",
              file=sys.stderr)
        return 1
    return sl.run_unittests("faults_e2e", rest)


if __name__ == "__main__":
    sys.exit(main())
