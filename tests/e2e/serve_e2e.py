#!/usr/bin/python3
"""End-to-end tests of `fima serve` with the clients a plant uses.

A replay folder written by `fima simulate` (a docking approach of the simulated IR camera, with its
exact calibration.json) is served in a loop by the real `fima serve` process. Debian's `mbpoll`
and `python3-pymodbus` read the Modbus registers, `fima client` subscribes to the binary stream,
and every value read is compared with what `fima detect` reports for the same frame (the frame
number in the registers names the file). Also: illegal addresses and values, 8 concurrent Modbus
clients, the service's exit codes (a store it cannot open, a port in use, SIGTERM, --run-for), and
sd_notify (readiness, watchdog pings that stop when the capture thread is frozen, stopping). Smoke,
for the sanitizer build: one read on each port (Modbus, the stream, the web API), then SIGTERM.

Usage: serve_e2e.py --fima PATH [unittest arguments, e.g. a test class name]
Exits non-zero when a test fails, when a client program is missing, or when no test ran.
"""

import argparse
import json
import os
import signal
import socket
import struct
import subprocess
import sys
import tempfile
import threading
import time
import unittest

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "soak"))
import soakload as sl  # noqa: E402

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..", "client", "python"))
import fima_client  # noqa: E402

FIMA = None  # set in main()
PAYLOAD = "DAH-e2e-station-07"
FRAMES = 12
RESULT_REGISTERS = 97  # map versions 4 and 5 (docs/modbus.md)

# docs/modbus.md: status bits
READY, PATTERN_SEEN, POSE_VALID, FAULT, DOCKING_VALID, LIGHT_ON = 1 << 0, 1 << 1, 1 << 2, 1 << 5, 1 << 6, 1 << 7


def free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def wait_for_port(port, proc, timeout=30.0):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            raise AssertionError(f"fima serve exited early with {proc.returncode}")
        try:
            with socket.create_connection(("127.0.0.1", port), timeout=0.5):
                return
        except OSError:
            time.sleep(0.1)
    raise AssertionError(f"nothing listens on port {port} after {timeout} s")


def u32(regs, at):
    return (regs[at] << 16) | regs[at + 1]


def i32(regs, at):
    v = u32(regs, at)
    return v - (1 << 32) if v & 0x80000000 else v


def decode_block(regs):
    """The result block (docs/modbus.md), high word first."""
    assert len(regs) == RESULT_REGISTERS, len(regs)
    length = regs[33]
    raw = b"".join(struct.pack(">H", r) for r in regs[34:66])[:length]
    return {
        "status": regs[0],
        "map_version": regs[1],
        "sequence": u32(regs, 2),
        "capture_time_ms": (u32(regs, 4) << 32) | u32(regs, 6),
        "frame_number": u32(regs, 8),
        "x_mm": i32(regs, 10) / 100.0,
        "y_mm": i32(regs, 12) / 100.0,
        "z_mm": i32(regs, 14) / 100.0,
        "roll_deg": i32(regs, 16) / 1000.0,
        "pitch_deg": i32(regs, 18) / 1000.0,
        "yaw_deg": i32(regs, 20) / 1000.0,
        "rms_px": regs[28] / 1000.0,
        "mask": regs[29],
        "id_top_right": regs[30],
        "id_bottom_left": regs[31],
        "read_by": regs[32],
        "payload": raw.decode("utf-8"),
        "reads": u32(regs, 66),
        "fps": regs[72] / 10.0,
        "skipped_frames": u32(regs, 77),
        # map version 3: the pose's status and uncertainty, the image
        "pose_status": regs[79],
        "corners": regs[80],
        "sd_mm": [regs[81 + k] / 100.0 for k in range(3)],
        "sd_deg": [regs[84 + k] / 1000.0 for k in range(3)],
        "dock_sd": [regs[87] / 100.0, regs[88] / 100.0, regs[89] / 1000.0],
        "image_white": regs[90],
        "image_noise": regs[91] / 100.0,
        # map version 4: stamped at each read
        "reader_ms": u32(regs, 92),
        "age_ms": u32(regs, 94),
        "clock": regs[96],
    }


class Fixture:
    """One replay folder, the detector's own reading of each of its frames, and one server."""

    def __init__(self):
        self.tmp = tempfile.TemporaryDirectory(prefix="fima-e2e-")
        self.dir = self.tmp.name
        self.replay = os.path.join(self.dir, "replay")
        subprocess.run([FIMA, "simulate", "--out-dir", self.replay, "--frames", str(FRAMES), "--start", "3.5",
                        "--payload", PAYLOAD], check=True, capture_output=True, text=True)
        files = sorted(f for f in os.listdir(self.replay) if f.endswith(".png"))
        assert len(files) == FRAMES, files
        self.expected = []
        for f in files:
            out = subprocess.run([FIMA, "detect", "--json", "--calib", os.path.join(self.replay, "calibration.json"),
                                  "--size", "50mm", os.path.join(self.replay, f)],
                                 check=True, capture_output=True, text=True).stdout
            self.expected.append(json.loads(out))
        self.modbus_port, self.stream_port, self.web_port = free_port(), free_port(), free_port()
        self.log = open(os.path.join(self.dir, "serve.log"), "w+")
        self.db = os.path.join(self.dir, "fima.db")
        self.proc = subprocess.Popen(
            [FIMA, "serve", "--db", self.db, "--camera", self.replay, "--loop",
             "--modbus-port", str(self.modbus_port), "--stream-port", str(self.stream_port),
             "--web-port", str(self.web_port), "--status-interval", "1"], stdout=self.log, stderr=subprocess.STDOUT)
        wait_for_port(self.modbus_port, self.proc)
        wait_for_port(self.stream_port, self.proc)
        wait_for_port(self.web_port, self.proc)

    def pattern(self, frame_number):
        """What `fima detect` read in the frame the server numbered `frame_number`."""
        detections = self.expected[frame_number % FRAMES]["detections"]
        dah = [d for d in detections if d.get("type") == "dah"]
        assert len(dah) == 1, detections
        return dah[0]

    def server_log(self):
        self.log.flush()
        self.log.seek(0)
        return self.log.read()

    def close(self):
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        code = self.proc.returncode
        log = self.server_log()
        self.log.close()
        self.tmp.cleanup()
        return code, log


class ServedReplay(unittest.TestCase):
    """Base: one server for the class; a client sees the same values as the detector."""

    fx = None

    @classmethod
    def setUpClass(cls):
        cls.fx = Fixture()

    @classmethod
    def tearDownClass(cls):
        code, log = cls.fx.close()
        if code != 0:
            raise AssertionError(f"fima serve exited with {code} after SIGTERM:\n{log}")

    def wait_for_read(self, read_block, timeout=20.0):
        deadline = time.monotonic() + timeout
        block = None
        while time.monotonic() < deadline:
            block = read_block()
            if block["status"] & POSE_VALID:
                return block
            time.sleep(0.05)
        self.fail(f"no valid pose in the registers after {timeout} s: {block}\n{self.fx.server_log()}")

    def assert_matches_detector(self, got, frame_number):
        want = self.fx.pattern(frame_number)
        self.assertEqual(got["payload"], want["payload"])
        self.assertEqual(got["id_top_right"], want["ids"]["top_right"])
        self.assertEqual(got["id_bottom_left"], want["ids"]["bottom_left"])
        pose = want["pose"]
        # The registers hold 0.01 mm and 0.001 deg; the server's pose is seeded by the previous
        # frame's, the detector's by IPPE: both converge to the same minimum.
        for k, axis in enumerate(("x_mm", "y_mm", "z_mm")):
            self.assertAlmostEqual(got[axis], pose["translation_mm"][k], delta=0.02, msg=axis)
        for axis in ("roll", "pitch", "yaw"):
            diff = (got[axis + "_deg"] - pose["euler_deg"][axis] + 180.0) % 360.0 - 180.0  # roll is near +-180
            self.assertLessEqual(abs(diff), 0.005, msg=f"{axis}: {got[axis + '_deg']} vs {pose['euler_deg'][axis]}")


class Modbus(ServedReplay):
    def client(self):
        from pymodbus.client import ModbusTcpClient
        c = ModbusTcpClient("127.0.0.1", port=self.fx.modbus_port, timeout=3)
        self.assertTrue(c.connect(), "pymodbus cannot connect")
        self.addCleanup(c.close)
        return c

    def read_block(self, client, holding=False):
        fn = client.read_holding_registers if holding else client.read_input_registers
        rr = fn(0, RESULT_REGISTERS, slave=1)
        self.assertFalse(rr.isError(), rr)
        return decode_block(rr.registers)

    def test_input_registers_match_the_detector(self):
        c = self.client()
        block = self.wait_for_read(lambda: self.read_block(c))
        self.assertEqual(block["map_version"], 5)
        self.assertEqual(block["skipped_frames"], 0)
        # How current it is, without a clock of the PLC's own: the result's age at this read, the
        # reader's millisecond counter, whether its wall clock is synchronised (the kernel knows).
        self.assertLess(block["age_ms"], 2000)
        self.assertIn(block["clock"], (1, 2))
        # Why the pose is valid, and how sure: what the detector's own pose of the frame says.
        self.assertEqual(block["pose_status"], 0)
        self.assertEqual(block["corners"], 16)
        want = self.fx.pattern(block["frame_number"])["pose"]
        self.assertEqual(want["status"], "valid")
        for k in range(3):
            self.assertAlmostEqual(block["sd_mm"][k], want["translation_sd_mm"][k], delta=0.011)
            self.assertAlmostEqual(block["sd_deg"][k], want["rotation_sd_deg"][k], delta=0.0011)
            self.assertGreater(block["sd_deg"][k] + block["sd_mm"][k], 0)
        # The default docking geometry (the identity mounting): the docking output's deviations too.
        self.assertTrue(all(v > 0 for v in block["dock_sd"]), block["dock_sd"])
        self.assertTrue(block["status"] & DOCKING_VALID, hex(block["status"]))
        self.assertGreater(block["image_white"], 100)
        self.assertGreater(block["image_noise"], 0)
        for bit in (READY, PATTERN_SEEN, POSE_VALID, LIGHT_ON):
            self.assertTrue(block["status"] & bit, hex(block["status"]))
        self.assertFalse(block["status"] & FAULT, hex(block["status"]))
        self.assertEqual(block["mask"], 0x0F)
        self.assertEqual(block["read_by"], 1)
        self.assert_matches_detector(block, block["frame_number"])
        # Results move on: a later read is of a later frame, and still matches.
        time.sleep(0.3)
        later = self.read_block(c)
        self.assertGreater(later["sequence"], block["sequence"])
        self.assertGreater((later["reader_ms"] - block["reader_ms"]) % 2**32, 250)
        self.assert_matches_detector(later, later["frame_number"])
        self.assertGreater(later["reads"], 0)

    def test_holding_registers_mirror_the_input_registers(self):
        c = self.client()
        self.wait_for_read(lambda: self.read_block(c))
        block = self.read_block(c, holding=True)
        self.assertTrue(block["status"] & POSE_VALID)
        self.assert_matches_detector(block, block["frame_number"])

    def test_mbpoll_reads_the_same_block(self):
        c = self.client()
        self.wait_for_read(lambda: self.read_block(c))
        out = subprocess.run(["mbpoll", "-m", "tcp", "-p", str(self.fx.modbus_port), "-a", "1", "-t", "3", "-0",
                              "-r", "0", "-c", str(RESULT_REGISTERS), "-1", "127.0.0.1"],
                             capture_output=True, text=True, timeout=20)
        self.assertEqual(out.returncode, 0, out.stdout + out.stderr)
        regs = {}
        for line in out.stdout.splitlines():
            line = line.strip()
            if line.startswith("[") and "]:" in line:
                ref, value = line[1:].split("]:", 1)
                regs[int(ref)] = int(value.split()[0]) & 0xFFFF
        self.assertEqual(sorted(regs), list(range(RESULT_REGISTERS)), out.stdout)
        block = decode_block([regs[k] for k in range(RESULT_REGISTERS)])
        self.assertTrue(block["status"] & POSE_VALID)
        self.assert_matches_detector(block, block["frame_number"])

    def test_illegal_addresses_and_values_get_modbus_exceptions(self):
        c = self.client()
        for rr in (c.read_input_registers(RESULT_REGISTERS, 1, slave=1),  # just past the block
                   c.read_input_registers(80, 20, slave=1),  # straddles its end
                   c.read_holding_registers(RESULT_REGISTERS, 3, slave=1),  # between the blocks
                   c.read_input_registers(100, 1, slave=1),  # the control block is holding only
                   c.write_register(0, 1, slave=1),  # the result block is read-only
                   c.write_registers(103, [0, 0], slave=1)):  # runs past the control block
            self.assertTrue(rr.isError(), rr)
            self.assertEqual(rr.exception_code, 2, rr)
        for register, value in ((102, 7),  # light: 0 or 1
                                (100, 1),  # trigger: reserved, 0 only (no triggered mode)
                                (103, 2)):  # profile: reserved, 0 only
            rr = c.write_register(register, value, slave=1)
            self.assertTrue(rr.isError(), rr)
            self.assertEqual(rr.exception_code, 3, rr)
        self.assertFalse(c.write_registers(100, [0], slave=1).isError())  # 0 is accepted
        out = subprocess.run(["mbpoll", "-m", "tcp", "-p", str(self.fx.modbus_port), "-t", "3", "-0", "-r", "200",
                              "-c", "2", "-1", "127.0.0.1"], capture_output=True, text=True, timeout=20)
        self.assertNotEqual(out.returncode, 0)
        self.assertIn("Illegal data address", out.stdout + out.stderr)
        # The server keeps serving.
        self.assertTrue(self.read_block(c)["status"] & READY)

    def test_light_control_register_switches_the_light(self):
        c = self.client()
        self.wait_for_read(lambda: self.read_block(c))
        try:
            self.assertFalse(c.write_register(102, 0, slave=1).isError())
            self.assertEqual(c.read_holding_registers(102, 1, slave=1).registers, [0])
            deadline = time.monotonic() + 5
            while self.read_block(c)["status"] & LIGHT_ON and time.monotonic() < deadline:
                time.sleep(0.05)
            self.assertFalse(self.read_block(c)["status"] & LIGHT_ON)
        finally:
            c.write_register(102, 1, slave=1)

    def test_keep_alive_and_identification_on_one_connection(self):
        """FC08/0 (a PLC stack's keep-alive), FC43/14 (device identification), a refused request and
        one a byte too long are each answered, and the same TCP connection goes on serving reads
        (pymodbus reconnects silently, so its local port is compared)."""
        from pymodbus.diag_message import ReturnQueryDataRequest
        from pymodbus.mei_message import ReadDeviceInformationRequest
        c = self.client()
        self.wait_for_read(lambda: self.read_block(c))
        port = c.socket.getsockname()[1]
        echo = c.execute(ReturnQueryDataRequest(message=0xA537, unit=1))
        self.assertFalse(echo.isError(), echo)
        self.assertEqual(list(echo.message), [0xA537])
        info = c.execute(ReadDeviceInformationRequest(read_code=1, object_id=0, unit=1))
        self.assertFalse(info.isError(), info)
        self.assertEqual(info.information[0], b"FiMa-Reader project")
        self.assertEqual(info.information[1], b"fima-reader")
        version = subprocess.run([FIMA, "--version"], capture_output=True, text=True).stdout.split()[-1]
        self.assertEqual(info.information[2].decode(), version)
        self.assertTrue(c.read_input_registers(200, 2, slave=1).isError())  # ILLEGAL DATA ADDRESS
        # A read whose MBAP length counts one byte more than its PDU: exception 03 on the same socket.
        raw = bytes([0x12, 0x34, 0, 0, 0, 7, 1, 0x04, 0, 1, 0, 1, 0])
        c.socket.setblocking(True)  # pymodbus keeps it non-blocking
        c.socket.settimeout(3)
        c.socket.sendall(raw)
        reply = c.socket.recv(64)
        c.socket.setblocking(False)
        self.assertEqual(reply, bytes([0x12, 0x34, 0, 0, 0, 3, 1, 0x84, 0x03]))
        self.assertTrue(self.read_block(c)["status"] & READY)
        self.assertEqual(c.socket.getsockname()[1], port, "the server closed the connection")

    def test_light_register_reads_the_light_after_a_fresh_start(self):
        c = self.client()
        self.wait_for_read(lambda: self.read_block(c))
        status = self.read_block(c)["status"]
        light = c.read_holding_registers(102, 1, slave=1).registers[0]
        self.assertEqual(light, 1 if status & LIGHT_ON else 0, f"status {status:#06x}, register 102 {light}")

    def test_eight_concurrent_clients(self):
        first = self.client()  # one connection for the wait: the server holds max_clients (16) at once
        self.wait_for_read(lambda: self.read_block(first))
        errors, counts = [], [0] * 8

        def poll(k):
            from pymodbus.client import ModbusTcpClient
            c = ModbusTcpClient("127.0.0.1", port=self.fx.modbus_port, timeout=5)
            try:
                if not c.connect():
                    errors.append(f"client {k}: cannot connect")
                    return
                last = -1
                for _ in range(40):
                    rr = c.read_input_registers(0, RESULT_REGISTERS, slave=1)
                    if rr.isError():
                        errors.append(f"client {k}: {rr}")
                        return
                    b = decode_block(rr.registers)
                    if b["payload"] != PAYLOAD or b["sequence"] < last:
                        errors.append(f"client {k}: {b}")
                        return
                    last = b["sequence"]
                    counts[k] += 1
            finally:
                c.close()

        threads = [threading.Thread(target=poll, args=(k,)) for k in range(8)]
        for t in threads:
            t.start()
        for t in threads:
            t.join(60)
        self.assertEqual(errors, [])
        self.assertEqual(counts, [40] * 8)


class Stream(ServedReplay):
    def test_fima_client_receives_results_that_match_the_detector(self):
        out = subprocess.run([FIMA, "client", f"127.0.0.1:{self.fx.stream_port}", "--json", "--count", "20",
                              "--timeout", "10"], capture_output=True, text=True, timeout=60)
        self.assertEqual(out.returncode, 0, out.stdout + out.stderr)
        results = [json.loads(line) for line in out.stdout.splitlines() if line.strip()]
        results = [r for r in results if r.get("type") == "result"]
        self.assertEqual(len(results), 20, out.stdout)
        frames = [r["frame_number"] for r in results]
        self.assertEqual(frames, sorted(frames), "results leave in frame order")
        for r in results:
            self.assertTrue(r["pose_valid"], r)
            got = dict(payload=r["payload"], id_top_right=r["id_top_right"], id_bottom_left=r["id_bottom_left"],
                       **{k: r["pose"][k] for k in ("x_mm", "y_mm", "z_mm", "roll_deg", "pitch_deg", "yaw_deg")})
            self.assert_matches_detector(got, r["frame_number"])

    def test_sixteen_subscribers_at_once(self):
        procs = [subprocess.Popen([FIMA, "client", f"127.0.0.1:{self.fx.stream_port}", "--json", "--count", "30",
                                   "--timeout", "10"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
                 for _ in range(16)]
        for p in procs:
            stdout, stderr = p.communicate(timeout=90)
            self.assertEqual(p.returncode, 0, stderr)
            lines = [json.loads(line) for line in stdout.splitlines() if line.strip()]
            self.assertEqual(sum(1 for r in lines if r.get("type") == "result"), 30)
            self.assertTrue(all(r["payload"] == PAYLOAD for r in lines if r.get("type") == "result"))


class PythonClient(ServedReplay):
    """The Python client library (client/python/fima_client) against the running server, and the
    stream's documented figures measured as an integrator would: heartbeat period, the client's
    idle timeout honoured, what a client that paused 7 s reads, reconnection."""

    def connect(self, **options):
        c = fima_client.connect("127.0.0.1", self.fx.stream_port, **options)
        self.addCleanup(c.close)
        return c

    def test_results_match_the_detector(self):
        c = self.connect(name="e2e python")
        self.assertTrue(c.server_hello["capabilities"] & 0x10, c.server_hello)  # the timing group
        got = []
        for r in c.results():
            got.append(r)
            if len(got) == 20:
                break
        for r in got:
            self.assertTrue(r.pose_valid, r)
            self.assertEqual(r.validity.pose_status, "valid")
            self.assertTrue(r.timing.ready and not r.timing.fault, r.timing)
            self.assertLess(r.timing.age_ms, 2000)
            self.assertGreaterEqual(r.timing.arrival_age_ms, r.timing.age_ms)
            self.assert_matches_detector(dict(payload=r.payload, id_top_right=r.id_top_right,
                                              id_bottom_left=r.id_bottom_left, **r.pose._asdict()), r.frame_number)

    def gaps(self, c, seconds):
        """The silences between frames received over `seconds` (HEARTBEATs and RESULTs alike)."""
        times = []
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            c.receive()
            times.append(time.monotonic())
        return [b - a for a, b in zip(times, times[1:])]

    def test_heartbeats_come_one_interval_after_the_last_frame(self):
        # One RESULT an hour at most: after the first, only heartbeats, 1 s after the last frame.
        c = self.connect(min_interval_ms=3_600_000)
        self.assertEqual(c.server_hello["heartbeat_interval_ms"], 1000)
        while not isinstance(c.receive(), fima_client.Result):
            pass
        gaps = self.gaps(c, 4.5)
        self.assertGreaterEqual(len(gaps), 3, gaps)
        for g in gaps:
            self.assertGreater(g, 0.9, gaps)
            self.assertLess(g, 1.3, gaps)  # it was ~2.0 s after a RESULT before

    def test_the_clients_idle_timeout_is_honoured(self):
        # A client that gives up after 1.5 s of silence: heartbeats every 0.5 s.
        c = self.connect(min_interval_ms=3_600_000, timeout=1.5)
        self.assertEqual(c.server_hello["heartbeat_interval_ms"], 500)
        gaps = self.gaps(c, 3.0)
        self.assertGreaterEqual(len(gaps), 4, gaps)
        self.assertLess(max(gaps), 0.8, gaps)  # never near the client's 1.5 s

    def test_a_client_that_paused_seven_seconds(self):
        """What docs/protocol.md §5 "Drops" says: the buffered results first, then a RESULT with
        `dropped`, then results at most 1 s old when sent; with max_age the stale ones never reach
        the caller."""
        plain = self.connect(timeout=15)
        fresh = self.connect(timeout=15, max_age_ms=200)
        for c in (plain, fresh):
            for _ in range(5):
                next(c.results())
        time.sleep(7)
        # Both read again at once (a client that does not read for write_timeout, 10 s, is closed).
        got = []
        reader = threading.Thread(target=lambda: got.extend(next(fresh.results()) for _ in range(30)))
        reader.start()
        buffered, oldest = 0, 0.0
        while True:
            r = next(plain.results())
            if r.dropped > 0:
                break
            buffered += 1
            oldest = max(oldest, r.timing.arrival_age_ms)
        after = [next(plain.results()) for _ in range(30)]
        reader.join(30)
        print(f"\n  paused 7 s: {buffered} buffered results (oldest {oldest:.0f} ms on arrival), then "
              f"{r.dropped} dropped; then sent at most {max(x.timing.age_ms for x in [r] + after)} ms old; "
              f"with max_age 200 ms: {fresh.stale_dropped} stale dropped, the oldest returned "
              f"{max([x.timing.arrival_age_ms for x in got] or [0]):.0f} ms", file=sys.stderr)
        self.assertLess(buffered, 100, "the socket buffers hold more than documented")
        self.assertGreater(oldest, 6000)  # and they are recognised as old
        self.assertLessEqual(max(x.timing.age_ms for x in [r] + after), 1000)
        self.assertEqual(len(got), 30)
        self.assertGreater(fresh.stale_dropped, 0)
        self.assertLessEqual(max(x.timing.arrival_age_ms for x in got), 200)


class Reconnect(unittest.TestCase):
    """The Python client with reconnect on, across a restart of the reader on the same ports."""

    def test_results_go_on_after_a_restart(self):
        tmp = tempfile.TemporaryDirectory(prefix="fima-e2e-reconnect-")
        self.addCleanup(tmp.cleanup)
        replay = os.path.join(tmp.name, "replay")
        subprocess.run([FIMA, "simulate", "--out-dir", replay, "--frames", "6", "--payload", PAYLOAD],
                       check=True, capture_output=True)
        ports = [free_port(), free_port(), free_port()]
        log = open(os.path.join(tmp.name, "serve.log"), "w+")
        self.addCleanup(log.close)

        def serve():
            p = subprocess.Popen([FIMA, "serve", "--db", os.path.join(tmp.name, "fima.db"), "--camera", replay,
                                  "--loop", "--modbus-port", str(ports[0]), "--stream-port", str(ports[1]),
                                  "--web-port", str(ports[2])], stdout=log, stderr=subprocess.STDOUT)
            wait_for_port(ports[1], p)
            return p

        proc = serve()
        c = fima_client.connect("127.0.0.1", ports[1], reconnect=True, timeout=3)
        self.addCleanup(c.close)
        results = c.results()
        first = [next(results) for _ in range(5)]
        proc.send_signal(signal.SIGTERM)
        self.assertEqual(proc.wait(30), 0)
        proc = serve()
        self.addCleanup(lambda: (proc.send_signal(signal.SIGTERM), proc.wait(30)))
        later = [next(results) for _ in range(5)]
        self.assertGreaterEqual(c.reconnects, 1)
        self.assertTrue(all(r.payload == PAYLOAD for r in first + later))


class Smoke(ServedReplay):
    """One read on each port of a served replay, for the sanitizer build (tests/CMakeLists.txt): a
    sanitizer report or a leak at exit makes the SIGTERM exit code other than 0, which
    tearDownClass fails on."""

    def test_each_port_serves_the_same_results(self):
        from pymodbus.client import ModbusTcpClient
        c = ModbusTcpClient("127.0.0.1", port=self.fx.modbus_port, timeout=10)
        self.assertTrue(c.connect(), "pymodbus cannot connect")
        self.addCleanup(c.close)

        def read_block():
            rr = c.read_input_registers(0, RESULT_REGISTERS, slave=1)
            self.assertFalse(rr.isError(), rr)
            return decode_block(rr.registers)

        block = self.wait_for_read(read_block, timeout=60)
        self.assert_matches_detector(block, block["frame_number"])

        out = subprocess.run([FIMA, "client", f"127.0.0.1:{self.fx.stream_port}", "--json", "--count", "5",
                              "--timeout", "30"], capture_output=True, text=True, timeout=120)
        self.assertEqual(out.returncode, 0, out.stdout + out.stderr)
        results = [r for r in map(json.loads, filter(str.strip, out.stdout.splitlines())) if r.get("type") == "result"]
        self.assertEqual(len(results), 5, out.stdout)
        for r in results:
            got = dict(payload=r["payload"], id_top_right=r["id_top_right"], id_bottom_left=r["id_bottom_left"],
                       **{k: r["pose"][k] for k in ("x_mm", "y_mm", "z_mm", "roll_deg", "pitch_deg", "yaw_deg")})
            self.assert_matches_detector(got, r["frame_number"])

        api = sl.Api(self.fx.web_port, timeout=60)
        status, state = api.get("/api/auth/state")
        self.assertEqual((status, state["setup_required"]), (200, True), state)
        api.setup_admin(code=lambda: sl.read_setup_code(self.fx.log.name, self.fx.db))
        status, body = api.get("/api/status")
        self.assertEqual(status, 200, body)
        self.assertTrue(body["service"]["camera_ok"], body)
        self.assertGreater(body["service"]["reads"], 0, body)
        status, body = api.put("/api/settings", "not an object")
        self.assertEqual(status, 400, body)


class ServeCommand(unittest.TestCase):
    """The service's exit codes and its clean stop."""

    def setUp(self):
        self.tmp = tempfile.TemporaryDirectory(prefix="fima-e2e-cli-")
        self.addCleanup(self.tmp.cleanup)

    def serve(self, *args, timeout=60):
        return subprocess.run([FIMA, "serve", "--status-interval", "1", *args], capture_output=True, text=True,
                              timeout=timeout)

    def ports(self):
        return ["--modbus-port", str(free_port()), "--stream-port", str(free_port()), "--web-port", str(free_port())]

    def test_run_for_ends_cleanly_with_exit_0(self):
        db = os.path.join(self.tmp.name, "fima.db")
        out = self.serve("--db", db, "--run-for", "2", *self.ports())
        self.assertEqual(out.returncode, 0, out.stderr)
        self.assertIn("status:", out.stdout + out.stderr)
        self.assertTrue(os.path.exists(db))

    def test_a_store_in_a_missing_folder_is_exit_1(self):
        out = self.serve("--db", os.path.join(self.tmp.name, "no", "such", "fima.db"), "--run-for", "1",
                         *self.ports())
        self.assertEqual(out.returncode, 1, out.stdout + out.stderr)
        self.assertIn("fima.db", out.stderr)

    def test_a_corrupt_store_is_exit_1_and_left_alone(self):
        db = os.path.join(self.tmp.name, "fima.db")
        with open(db, "wb") as f:
            f.write(b"this is not a database" * 100)
        out = self.serve("--db", db, "--run-for", "1", *self.ports())
        self.assertEqual(out.returncode, 1, out.stdout + out.stderr)
        with open(db, "rb") as f:
            self.assertTrue(f.read().startswith(b"this is not a database"))

    def test_a_port_in_use_is_exit_1(self):
        with socket.socket() as s:
            s.bind(("127.0.0.1", 0))
            s.listen()
            busy = s.getsockname()[1]
            out = self.serve("--db", os.path.join(self.tmp.name, "fima.db"), "--run-for", "1", "--modbus-port",
                             str(busy), "--stream-port", str(free_port()), "--web-port", str(free_port()))
            self.assertEqual(out.returncode, 1, out.stdout + out.stderr)
            self.assertIn(str(busy), out.stderr)
            out = self.serve("--db", os.path.join(self.tmp.name, "fima.db"), "--run-for", "1", "--modbus-port",
                             str(free_port()), "--stream-port", str(busy), "--web-port", str(free_port()))
            self.assertEqual(out.returncode, 1, out.stdout + out.stderr)
            out = self.serve("--db", os.path.join(self.tmp.name, "fima.db"), "--run-for", "1", "--modbus-port",
                             str(free_port()), "--stream-port", str(free_port()), "--web-port", str(busy))
            self.assertEqual(out.returncode, 1, out.stdout + out.stderr)
            self.assertIn("web: cannot listen on 127.0.0.1:" + str(busy), out.stderr)

    def test_a_bad_bind_address_is_exit_1(self):
        out = self.serve("--db", os.path.join(self.tmp.name, "fima.db"), "--run-for", "1", "--bind", "not-an-ip",
                         *self.ports())
        self.assertEqual(out.returncode, 1, out.stdout + out.stderr)
        self.assertIn("not-an-ip", out.stderr)

    def test_simulate_refuses_bad_input(self):
        out_dir = os.path.join(self.tmp.name, "replay")
        ok = subprocess.run([FIMA, "simulate", "--out-dir", out_dir, "--frames", "2"], capture_output=True, text=True)
        self.assertEqual(ok.returncode, 0, ok.stderr)
        for args, says in ((["--out-dir", out_dir, "--frames", "2"], "--force"),  # a replay is already there
                           (["--out-dir", out_dir + "2", "--frames", "0"], "frames"),
                           (["--out-dir", out_dir + "3", "--payload", ""], "payload"),
                           (["--out-dir", out_dir + "4", "--size", "3mm"], ""),
                           (["--out-dir", out_dir + "5", "--near-mm", "400"], "approach distances"),
                           (["--out-dir", out_dir + "6", "--yaw-deg", "nan"], "finite"),
                           (["--out-dir", out_dir + "7", "--offset-mm", "10"], "offset")):
            out = subprocess.run([FIMA, "simulate", *args], capture_output=True, text=True)
            self.assertEqual(out.returncode, 2, f"{args}: {out.stdout}{out.stderr}")
            self.assertIn("fima: error:", out.stderr)
            self.assertIn(says, out.stderr)
        self.assertEqual(len([f for f in os.listdir(out_dir) if f.endswith(".png")]), 2)  # left whole

    def test_simulate_writes_another_approach_for_a_second_camera(self):
        # Another payload on another path: the feed of a second camera (issue 24).
        def first_truth(folder):
            with open(os.path.join(folder, "frames.jsonl")) as f:
                return json.loads(f.readline())["truth"]
        default, other = os.path.join(self.tmp.name, "cam1"), os.path.join(self.tmp.name, "cam2")
        for folder, args in ((default, []), (other, ["--payload", "BAY-2", "--far-mm", "200", "--near-mm", "150",
                                                     "--offset-mm", "-30,5", "--yaw-deg", "-10", "--pitch-deg", "4"])):
            out = subprocess.run([FIMA, "simulate", "--out-dir", folder, "--frames", "2", *args], capture_output=True,
                                 text=True)
            self.assertEqual(out.returncode, 0, out.stderr)
        t1, t2 = first_truth(default), first_truth(other)
        self.assertEqual(t1["payload"], "DAH-pattern")
        self.assertEqual(t2["payload"], "BAY-2")
        z1, z2 = t1["camera_from_marker"]["translation_mm"][2], t2["camera_from_marker"]["translation_mm"][2]
        self.assertAlmostEqual(z1, 300, delta=1)  # the default path's far end
        self.assertAlmostEqual(z2, 200, delta=1)
        self.assertNotEqual(t1["camera_from_marker"]["rotation"], t2["camera_from_marker"]["rotation"])
        # The second feed reads as its own payload.
        out = subprocess.run([FIMA, "detect", "--json", os.path.join(other, "frame-000000.png")], capture_output=True,
                             text=True)
        self.assertEqual(out.returncode, 0, out.stderr)
        self.assertIn('"BAY-2"', out.stdout)

    def test_sigterm_stops_it_with_exit_0(self):
        modbus = free_port()
        proc = subprocess.Popen([FIMA, "serve", "--db", os.path.join(self.tmp.name, "fima.db"), "--modbus-port",
                                 str(modbus), "--stream-port", str(free_port()), "--web-port", str(free_port())],
                                stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        try:
            wait_for_port(modbus, proc)
            time.sleep(1)
            proc.send_signal(signal.SIGTERM)
            out, _ = proc.communicate(timeout=15)
        finally:
            if proc.poll() is None:
                proc.kill()
        self.assertEqual(proc.returncode, 0, out)
        self.assertIn("stopping", out)

    def test_sigterm_during_start_up_is_exit_0(self):
        # The signal arrives while the store opens and the listeners bind: it is held, then handled.
        proc = subprocess.Popen([FIMA, "serve", "--db", os.path.join(self.tmp.name, "early.db"), "--modbus-port",
                                 str(free_port()), "--stream-port", str(free_port()), "--web-port", str(free_port())],
                                stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        try:
            first = ""
            while "service: starting" not in first:
                line = proc.stdout.readline()
                self.assertTrue(line, f"fima serve ended before it logged its start:\n{first}")
                first += line
            proc.send_signal(signal.SIGTERM)
            out, _ = proc.communicate(timeout=30)
        finally:
            if proc.poll() is None:
                proc.kill()
        self.assertEqual(proc.returncode, 0, first + out)
        self.assertIn("stopping", out)


class NotifySocket:
    """systemd's side of sd_notify: an AF_UNIX datagram socket; a thread collects the messages."""

    def __init__(self, folder):
        self.path = os.path.join(folder, "notify.sock")
        self.sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
        self.sock.bind(self.path)
        self.sock.settimeout(0.2)
        self.messages = []  # (monotonic time, text)
        self.lock = threading.Lock()
        self.done = threading.Event()
        self.thread = threading.Thread(target=self._receive, daemon=True)
        self.thread.start()

    def _receive(self):
        while not self.done.is_set():
            try:
                data = self.sock.recv(4096)
            except socket.timeout:
                continue
            with self.lock:
                self.messages.append((time.monotonic(), data.decode()))

    def wait_for(self, text, timeout=30.0, after=0.0):
        """The time of the first message after `after` that holds the line `text`."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            with self.lock:
                for t, m in self.messages:
                    if t > after and text in m.split("\n"):
                        return t
            time.sleep(0.05)
        raise AssertionError(f"no {text} within {timeout} s; got {self.lines()}")

    def pings(self, start, end):
        with self.lock:
            return [t for t, m in self.messages if start < t < end and m == "WATCHDOG=1"]

    def lines(self):
        with self.lock:
            return [m for _, m in self.messages]

    def close(self):
        self.done.set()
        self.thread.join()
        self.sock.close()


class SystemdNotify(unittest.TestCase):
    """sd_notify as the package's unit uses it (Type=notify, WatchdogSec=): READY=1 once serving,
    WATCHDOG=1 while the reader makes progress (and not while its capture thread is frozen),
    STOPPING=1 at the stop. This process plays systemd's part (docs/deploy.md)."""

    WATCHDOG_S = 2.0  # a stall counts after 1 s, checked every 0.5 s

    def setUp(self):
        self.tmp = tempfile.TemporaryDirectory(prefix="fima-e2e-notify-")
        self.addCleanup(self.tmp.cleanup)
        self.notify = NotifySocket(self.tmp.name)
        self.addCleanup(self.notify.close)

    def start(self, *args, watchdog=True):
        env = dict(os.environ, NOTIFY_SOCKET=self.notify.path)
        env.pop("WATCHDOG_PID", None)
        env.pop("WATCHDOG_USEC", None)
        if watchdog:
            env["WATCHDOG_USEC"] = str(int(self.WATCHDOG_S * 1e6))
        self.modbus = free_port()
        self.log = open(os.path.join(self.tmp.name, "serve.log"), "w+")
        self.addCleanup(self.log.close)
        proc = subprocess.Popen([FIMA, "serve", "--db", os.path.join(self.tmp.name, "fima.db"), "--modbus-port",
                                 str(self.modbus), "--stream-port", str(free_port()), "--web-port", str(free_port()),
                                 *args], stdout=self.log, stderr=subprocess.STDOUT, env=env)
        self.addCleanup(lambda: proc.poll() is None and (proc.kill(), proc.wait()))
        return proc

    def stop(self, proc):
        proc.send_signal(signal.SIGTERM)
        self.assertEqual(proc.wait(timeout=20), 0, self.server_log())
        return time.monotonic()

    def server_log(self):
        self.log.flush()
        self.log.seek(0)
        return self.log.read()

    def test_ready_pings_and_stopping_in_order(self):
        proc = self.start()
        ready = self.notify.wait_for("READY=1")
        # READY=1 comes once every listener is up: Modbus answers at once.
        with socket.create_connection(("127.0.0.1", self.modbus), timeout=1):
            pass
        first = self.notify.lines()[0].split("\n")
        self.assertEqual(first[0], "READY=1", self.notify.lines())
        self.assertTrue(first[1].startswith("STATUS=serving: camera sim"), first)
        time.sleep(3 * self.WATCHDOG_S)
        stopped = self.stop(proc)
        stopping = self.notify.wait_for("STOPPING=1", after=ready)
        pings = self.notify.pings(ready, stopping)
        # One every 0.5 s for 6 s: at least 8, and never a gap the watchdog would kill for.
        self.assertGreaterEqual(len(pings), 8, self.notify.lines())
        gaps = [b - a for a, b in zip([ready] + pings, pings + [stopping])]
        self.assertLess(max(gaps), self.WATCHDOG_S, gaps)
        self.assertEqual(self.notify.pings(stopping, stopped + 1), [], "no ping after STOPPING=1")
        self.assertTrue(any(m.startswith("STATUS=") and "fps" in m for m in self.notify.lines()),
                        "the status line goes to systemctl status too")

    def test_a_missing_camera_still_pings(self):
        # The capture loop is healthy (it retries the camera every second) and the pipeline is idle.
        proc = self.start("--camera", os.path.join("/dev", "video-fima-e2e-missing"))
        ready = self.notify.wait_for("READY=1")
        time.sleep(3 * self.WATCHDOG_S)
        stopping = self.stop(proc)
        pings = self.notify.pings(ready, stopping)
        self.assertGreaterEqual(len(pings), 8, self.notify.lines())
        self.assertIn("camera", self.server_log())

    def test_a_frozen_capture_thread_stops_the_pings(self):
        proc = self.start()
        self.notify.wait_for("READY=1")
        tid = capture_thread(proc.pid)
        with FrozenThread(tid):
            frozen = time.monotonic()
            time.sleep(4 * self.WATCHDOG_S)
            thawed = time.monotonic()
        # Pings go on until the stall is 1 s old (plus a tick), then none until the thread runs.
        late = [t for t in self.notify.pings(frozen, thawed) if t > frozen + 0.5 * self.WATCHDOG_S + 0.6]
        self.assertEqual(late, [], self.notify.lines())
        self.notify.wait_for("WATCHDOG=1", timeout=5, after=thawed)
        stopping = self.stop(proc)
        log = self.server_log()
        self.assertIn("watchdog: the capture loop has not run for", log)
        self.assertIn("no more pings", log)
        self.assertIn("watchdog: the reader makes progress again", log)
        self.assertGreater(stopping, thawed)

    def test_a_finished_replay_pings_while_its_loop_comes_round(self):
        # Issue 20: a replay's end made the capture thread exit, and "finished" counted as alive
        # for ever. Now the loop goes on in the finished state (Modbus bit 11): the pings go on,
        # and stop if that loop stalls.
        replay = os.path.join(self.tmp.name, "replay")
        subprocess.run([FIMA, "simulate", "--out-dir", replay, "--frames", "6"], check=True, capture_output=True)
        proc = self.start("--camera", replay)
        ready = self.notify.wait_for("READY=1")
        deadline = time.monotonic() + 30
        while "end of the replay: no more results" not in self.server_log():
            self.assertLess(time.monotonic(), deadline, self.server_log())
            time.sleep(0.1)
        finished = time.monotonic()
        time.sleep(2 * self.WATCHDOG_S)
        pings = self.notify.pings(max(ready, finished), time.monotonic())
        self.assertGreaterEqual(len(pings), 6, self.notify.lines())
        with FrozenThread(capture_thread(proc.pid)):
            frozen = time.monotonic()
            time.sleep(3 * self.WATCHDOG_S)
            thawed = time.monotonic()
        late = [t for t in self.notify.pings(frozen, thawed) if t > frozen + 0.5 * self.WATCHDOG_S + 0.6]
        self.assertEqual(late, [], self.notify.lines())
        self.notify.wait_for("WATCHDOG=1", timeout=5, after=thawed)
        self.stop(proc)
        self.assertIn("watchdog: the capture loop has not run for", self.server_log())

    def test_without_watchdog_usec_there_are_no_pings(self):
        proc = self.start(watchdog=False)
        ready = self.notify.wait_for("READY=1")
        time.sleep(2)
        stopping = self.stop(proc)
        self.notify.wait_for("STOPPING=1", after=ready)
        self.assertEqual(self.notify.pings(0, stopping + 1), [])

    def test_a_malformed_watchdog_usec_is_exit_1(self):
        env = dict(os.environ, NOTIFY_SOCKET=self.notify.path, WATCHDOG_USEC="twenty")
        out = subprocess.run([FIMA, "serve", "--db", os.path.join(self.tmp.name, "fima.db"), "--run-for", "1",
                              "--modbus-port", str(free_port()), "--stream-port", str(free_port()), "--web-port",
                              str(free_port())], capture_output=True, text=True, env=env, timeout=60)
        self.assertEqual(out.returncode, 1, out.stdout + out.stderr)
        self.assertIn("WATCHDOG_USEC", out.stderr)
        self.assertNotIn("READY=1", "\n".join(self.notify.lines()))


def capture_thread(pid, timeout=10.0):
    """The thread id of fima serve's capture loop (named fima-capture)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        for tid in os.listdir(f"/proc/{pid}/task"):
            with open(f"/proc/{pid}/task/{tid}/comm") as f:
                if f.read().strip() == "fima-capture":
                    return int(tid)
        time.sleep(0.1)
    raise AssertionError(f"no thread fima-capture in process {pid}")


class FrozenThread:
    """Stops one thread of another process, and only that one (ptrace PTRACE_SEIZE +
    PTRACE_INTERRUPT; SIGSTOP would stop every thread), as a driver hang would."""

    PTRACE_DETACH, PTRACE_SEIZE, PTRACE_INTERRUPT = 17, 0x4206, 0x4207
    WALL = 0x40000000

    def __init__(self, tid):
        import ctypes
        self.libc = ctypes.CDLL(None, use_errno=True)
        self.libc.ptrace.argtypes = [ctypes.c_long, ctypes.c_int, ctypes.c_void_p, ctypes.c_void_p]
        self.tid = tid

    def _ptrace(self, request):
        import ctypes
        if self.libc.ptrace(request, self.tid, None, None) != 0:
            e = ctypes.get_errno()
            raise AssertionError(f"ptrace({request}) on thread {self.tid}: {os.strerror(e)} "
                                 "(the test needs ptrace: root, or kernel.yama.ptrace_scope <= 1)")

    def __enter__(self):
        self._ptrace(self.PTRACE_SEIZE)
        self._ptrace(self.PTRACE_INTERRUPT)
        os.waitpid(self.tid, self.WALL)
        return self

    def __exit__(self, *exc):
        self._ptrace(self.PTRACE_DETACH)
        return False


def main():
    global FIMA
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--fima", required=True, help="the fima program under test")
    args, rest = parser.parse_known_args()
    FIMA = os.path.abspath(args.fima)
    for tool in ("mbpoll",):
        if subprocess.run(["which", tool], capture_output=True).returncode != 0:
            print(f"serve_e2e: {tool} is missing (packaging/install-deps.sh installs it)", file=sys.stderr)
            return 1
    try:
        import pymodbus  # noqa: F401
        from pymodbus.client import ModbusTcpClient  # noqa: F401
    except ImportError as e:
        print(f"serve_e2e: python3-pymodbus is missing or broken ({e}); packaging/install-deps.sh installs it",
              file=sys.stderr)
        return 1
    return sl.run_unittests("serve_e2e", rest)


if __name__ == "__main__":
    sys.exit(main())
