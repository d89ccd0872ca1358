"""The Python client's decoder against the golden frames of tests/data/protocol (written by an
independent encoder, make_golden.py): every field as the C++ golden test reads it, in version 1 and
version 2 sessions; and what the client sends (HELLO, SUBSCRIBE) to a local server that answers
with golden frames. Standard library only; run by ctest (client.PythonGolden)."""

import os
import socket
import struct
import sys
import threading
import unittest
import zlib

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, "..", "..", "client", "python"))
import fima_client  # noqa: E402

GOLDEN = os.path.join(HERE, "..", "data", "protocol")


def frame(name):
    """The single frame of a golden file, through the client's own frame reader."""
    c = fima_client.Client("unused")
    with open(os.path.join(GOLDEN, name), "rb") as f:
        c._buffer = bytearray(f.read())
    c._recv_seq = 0
    c._sock = None
    got = c._take_frame()
    assert got is not None and not c._buffer, name
    return got


def golden(name):
    with open(os.path.join(GOLDEN, name), "rb") as f:
        return f.read()


def wire(msg_type, sequence, payload, version):
    """A frame, encoded here (not by the client): header, payload, CRC-32 (docs/protocol.md §2)."""
    body = b"FIMA" + struct.pack("<BBHII", version, msg_type, 0, len(payload), sequence) + payload
    return body + struct.pack("<I", zlib.crc32(body))


def received(name, session_version=None, cameras=None, **options):
    """What Client.receive() does with the one frame of a golden file as the next thing the server
    sent, the connection closing after it: the Result, or the exception. The session's version is
    the frame's unless given; `cameras` the names the server's HELLO gave (version 2)."""
    c = fima_client.Client("unused", timeout=2, **options)
    data = golden(name)
    c._buffer = bytearray(data)
    c._recv_seq = struct.unpack_from("<I", data, 12)[0]
    ours, theirs = socket.socketpair()
    theirs.close()
    c._sock = ours
    c._heartbeat_every = None  # what open() sets up after the HELLO exchange
    c._delay = fima_client._ArrivalDelay()
    c._send_seq = 0
    c.version = data[4] if session_version is None else session_version
    c.cameras = cameras
    try:
        return c.receive(), c
    except fima_client.FimaError as e:
        return e, c
    finally:
        c.close()


class MaxAge(unittest.TestCase):
    """With max_age_ms, a result whose age cannot be told is not handed over: an unknown age is not
    a fresh one (docs/protocol.md §4.6)."""

    def test_a_result_without_the_timing_group(self):
        got, c = received("result_all_groups.bin", max_age_ms=200)
        self.assertIsInstance(got, fima_client.ConnectionClosed)
        self.assertEqual(c.stale_dropped, 1)
        got, c = received("result_all_groups.bin")
        self.assertIsInstance(got, fima_client.Result)
        self.assertEqual(c.stale_dropped, 0)

    def test_a_result_with_its_age(self):
        got, c = received("result_timing_group.bin", max_age_ms=200)
        self.assertIsInstance(got, fima_client.Result)
        self.assertEqual(got.timing.arrival_age_ms, 23)  # the session's first: no wait beyond it
        got, c = received("result_timing_group.bin", max_age_ms=20)
        self.assertIsInstance(got, fima_client.ConnectionClosed)
        self.assertEqual(c.stale_dropped, 1)


class Golden(unittest.TestCase):
    def test_result_with_every_first_release_group(self):
        msg_type, version, payload = frame("result_all_groups.bin")
        self.assertEqual((msg_type, version), (fima_client.RESULT, 1))
        r = fima_client.decode_result(payload)
        self.assertEqual((r.sequence, r.capture_time_ms, r.frame_number), (41, 1_700_000_000_123, 1234))
        self.assertTrue(r.pose_valid and r.docking_valid and r.pose_ambiguous)
        self.assertEqual((r.payload, r.id_top_right, r.id_bottom_left, r.submarker_mask), ("ST-042", 134, 479, 0x0B))
        self.assertEqual(r.pose, fima_client.Pose(12.5, -3.25, 250.0, 10.0, -20.0, 30.0))
        self.assertEqual(r.docking, fima_client.Docking(400.0, -15.0, 2.5))
        self.assertEqual((r.rms_px, r.latency_ms), (0.42, 12.5))
        self.assertEqual(r.counters.skipped_frames, 7)
        self.assertEqual(r.dropped, 3)
        self.assertIsNone(r.validity)
        self.assertIsNone(r.timing)
        self.assertEqual((r.camera, r.camera_name), (1, None))  # a version 1 session is camera 1's
        self.assertEqual(vars_of(fima_client.decode_result(payload, 1)), vars_of(r))

    def test_validity_and_timing_groups(self):
        r = fima_client.decode_result(frame("result_validity_group.bin")[2])
        self.assertEqual(r.validity.pose_status, "uncertain")
        self.assertEqual(r.validity.corners, 8)
        self.assertEqual(r.validity.sd_deg, (1.5, 1.25, 0.125))
        self.assertEqual(r.validity.docking_sd, (3.5, 4.25, 0.625))
        r = fima_client.decode_result(frame("result_timing_group.bin")[2])
        self.assertEqual(r.timing.reader_state, fima_client.STATE_READY)
        self.assertTrue(r.timing.ready)
        self.assertEqual(r.timing.clock, "synchronised")
        self.assertEqual((r.timing.age_ms, r.timing.sent_mono_ms), (23, 86_400_000))
        self.assertEqual(r.dropped, 2)

    def test_older_and_newer_fields(self):
        r = fima_client.decode_result(frame("result_counters_without_skipped_frames.bin")[2])
        self.assertEqual(r.counters.skipped_frames, 0)
        r = fima_client.decode_result(frame("result_newer_group_and_trailing_bytes.bin")[2])
        self.assertEqual((r.groups, r.payload, r.id_top_right), (0x81, "X", 7))
        self.assertEqual(fima_client.decode_result(frame("result_identity_utf8_payload.bin")[2]).payload,
                         "Dock ü-7 ✓")

    def test_heartbeats(self):
        h = fima_client.decode_heartbeat(frame("heartbeat.bin")[2])
        self.assertEqual(h, fima_client.Heartbeat(1_700_000_001_000, 17, None, None, None))
        self.assertEqual(h.camera_states, [])
        h = fima_client.decode_heartbeat(frame("heartbeat_reader_state.bin")[2])
        self.assertEqual(h.reader_state, fima_client.STATE_FAULT | fima_client.STATE_IMAGE_DEGRADED)
        h = fima_client.decode_heartbeat(frame("heartbeat_clocks.bin")[2])
        self.assertEqual((h.reader_state, h.clock, h.sent_mono_ms), (1, "not_synchronised", 86_400_500))
        self.assertEqual(h.camera_states, [])

    def test_hellos(self):
        msg_type, version, payload = frame("hello_server_v1.bin")
        self.assertEqual((msg_type, version), (fima_client.HELLO, 1))
        self.assertEqual(fima_client.decode_hello(payload, version),
                         fima_client.Hello(1, 1, 0x07, 15000, 1000, "fima-reader", None))
        self.assertEqual(fima_client.decode_hello(frame("hello_client_v1.bin")[2], 1, server=False),
                         fima_client.Hello(1, 1, 0, 5000, 0, "fima-stream-client", None))
        _, version, payload = frame("hello_client_v3_trailing_fields.bin")
        self.assertEqual(version, 3)
        self.assertEqual(fima_client.decode_hello(payload, version, server=False),  # its 4 trailing bytes ignored
                         fima_client.Hello(1, 3, 0x100, 5000, 0, "future", None))
        with self.assertRaises(ValueError):
            fima_client.decode_hello(frame("bad_payload_hello_version_range.bin")[2])

    def test_version_1_decodes_of_every_result(self):
        for name in ("result_all_groups.bin", "result_no_pattern_quality_only.bin",
                     "result_counters_without_skipped_frames.bin", "result_identity_utf8_payload.bin",
                     "result_validity_group.bin", "result_timing_group.bin",
                     "result_newer_group_and_trailing_bytes.bin"):
            _, version, payload = frame(name)
            self.assertEqual(version, 1, name)
            r = fima_client.decode_result(payload, version)
            self.assertEqual((r.camera, r.camera_name), (1, None), name)
            got, _ = received(name)
            self.assertIsInstance(got, fima_client.Result, name)
            if got.timing is not None:  # receive() adds the age on arrival
                got.timing = got.timing._replace(arrival_age_ms=None)
            self.assertEqual(vars_of(got), vars_of(r), name)

    def test_malformed_frames_and_payloads_are_refused(self):
        for name, code in (("malformed_bad_magic.bin", 1), ("malformed_bad_crc.bin", 2),
                           ("malformed_huge_length.bin", 3), ("malformed_unknown_core_type.bin", 4),
                           ("malformed_nonzero_flags.bin", 1), ("malformed_first_sequence_not_zero.bin", 7)):
            with self.assertRaises(fima_client.ProtocolError, msg=name) as e:
                frame(name)
            self.assertEqual(e.exception.code, code, name)
        for name in ("bad_payload_result_too_short.bin", "bad_payload_result_nan_pose.bin",
                     "bad_payload_result_payload_overruns.bin", "bad_payload_result_invalid_utf8.bin"):
            with self.assertRaises(ValueError, msg=name):
                fima_client.decode_result(frame(name)[2])

    def test_a_version_2_frame_in_a_version_1_session(self):
        got, _ = received("result_v2_camera.bin", session_version=1)
        self.assertIsInstance(got, fima_client.ProtocolError)
        self.assertEqual(got.code, 5)
        got, _ = received("result_all_groups.bin", session_version=2, cameras=["front", "rear"])
        self.assertIsInstance(got, fima_client.ProtocolError)
        self.assertEqual(got.code, 5)

    def test_arrival_delay(self):
        d = fima_client._ArrivalDelay()
        self.assertEqual(d.observe(1000, 5_001_000.4), 0.0)
        self.assertAlmostEqual(d.observe(1048, 5_001_048.4 + 700), 700.0, delta=0.1)


def vars_of(result):
    return {name: getattr(result, name) for name in fima_client.Result.__slots__}


class Version2(unittest.TestCase):
    """The frames of a version 2 session (several cameras), docs/protocol.md §4.1-§4.4."""

    def test_server_hello_lists_the_cameras(self):
        msg_type, version, payload = frame("hello_server_v2.bin")
        self.assertEqual((msg_type, version), (fima_client.HELLO, 2))
        h = fima_client.decode_hello(payload, version)
        self.assertEqual(h, fima_client.Hello(1, 2, 0x3F, 15000, 1000, "fima-reader", ["front", "rear"]))
        # read as version 1 (a v1 client's view): the fields up to the name, the list ignored
        self.assertEqual(fima_client.decode_hello(payload, 1),
                         fima_client.Hello(1, 2, 0x3F, 15000, 1000, "fima-reader", None))

    def test_client_hello_has_no_camera_list(self):
        msg_type, version, payload = frame("hello_client_v2.bin")
        self.assertEqual((msg_type, version), (fima_client.HELLO, 2))
        self.assertEqual(fima_client.decode_hello(payload, version, server=False),
                         fima_client.Hello(1, 2, 0, 5000, 0, "amr-7", None))
        self.assertEqual(fima_client.decode_hello(payload + b"\x01\x02", version, server=False).name, "amr-7")
        with self.assertRaises(ValueError):  # as a server's HELLO of version 2: its list is missing
            fima_client.decode_hello(payload, version)

    def test_server_hello_limits(self):
        base = struct.pack("<BBIII", 1, 2, 0x3F, 15000, 1000) + b"\x0bfima-reader"
        for tail in (b"\x00", b"\x21" + b"\x01a" * 33, b"\x02\x05front", b"\x01\x00", b"\x01\x21" + b"a" * 33,
                     b"\x01\x02\xc3\x28", b"\x02\x05front\x04rea"):
            with self.assertRaises(ValueError, msg=tail):
                fima_client.decode_hello(base + tail, 2)
        h = fima_client.decode_hello(base + b"\x01\x20" + b"a" * 32 + b"\xff\xff", 2)  # 32 bytes; then ignored
        self.assertEqual(h.cameras, ["a" * 32])
        with self.assertRaises(ValueError):  # a name above 64 bytes
            fima_client.decode_hello(struct.pack("<BBIII", 1, 2, 0, 0, 0) + b"\x41" + b"n" * 65 + b"\x01\x01a", 2)

    def test_result_names_its_camera(self):
        msg_type, version, payload = frame("result_v2_camera.bin")
        self.assertEqual((msg_type, version), (fima_client.RESULT, 2))
        r = fima_client.decode_result(payload, version)
        self.assertEqual((r.sequence, r.capture_time_ms, r.frame_number), (7, 1_700_000_000_500, 77))
        self.assertEqual((r.pattern_seen, r.pose_valid, r.docking_valid, r.pose_ambiguous), (True, True, True, False))
        self.assertEqual((r.read_by, r.groups, r.dropped, r.skipped), ("data_matrix", 0x11, 0, 0))
        self.assertEqual((r.submarker_mask, r.id_top_right, r.id_bottom_left, r.payload), (0x0F, 134, 479, "DAH-pattern"))
        self.assertEqual(r.counters, fima_client.Counters(7, 1, 0, 3, 60.0, 5.5, 9.25, 2))
        self.assertIsNone(r.pose)  # groups not sent
        self.assertIsNone(r.docking)
        self.assertIsNone(r.rms_px)
        self.assertIsNone(r.latency_ms)
        self.assertIsNone(r.validity)
        self.assertIsNone(r.timing)
        self.assertEqual((r.camera, r.camera_name), (2, "rear"))
        # the same payload read as version 1: the camera fields are trailing bytes, ignored
        r1 = fima_client.decode_result(payload, 1)
        self.assertEqual((r1.camera, r1.camera_name, r1.counters), (1, None, r.counters))
        got, c = received("result_v2_camera.bin", cameras=["front", "rear"])
        self.assertIsInstance(got, fima_client.Result)
        self.assertEqual(vars_of(got), vars_of(r))
        self.assertEqual(c.results_received, 1)

    def test_heartbeat_gives_each_cameras_state(self):
        msg_type, version, payload = frame("heartbeat_v2_camera_states.bin")
        self.assertEqual((msg_type, version), (fima_client.HEARTBEAT, 2))
        h = fima_client.decode_heartbeat(payload, version)
        self.assertEqual(h, fima_client.Heartbeat(1_700_000_001_000, 0, fima_client.STATE_READY, "synchronised",
                                                  123456, [fima_client.STATE_READY, fima_client.STATE_FAULT]))
        self.assertEqual(h.camera_states, [0x0001, 0x0002])
        self.assertEqual(fima_client.decode_heartbeat(payload, 1).camera_states, [])  # version 1: ignored
        got, _ = received("heartbeat_v2_camera_states.bin", cameras=["front", "rear"])
        self.assertEqual(got, h)
        # the version 1 heartbeats read alike in version 2 (no states: empty)
        self.assertEqual(fima_client.decode_heartbeat(frame("heartbeat_clocks.bin")[2], 2).camera_states, [])
        for tail in (b"\x00", b"\x21" + b"\x00\x00" * 33, b"\x02\x01\x00", b"\x01"):
            with self.assertRaises(ValueError, msg=tail):
                fima_client.decode_heartbeat(payload[:27] + tail, 2)

    def test_bad_version_2_results_are_refused(self):
        for name in ("bad_payload_result_v2_camera_zero.bin", "bad_payload_result_v2_no_camera.bin"):
            msg_type, version, payload = frame(name)
            self.assertEqual((msg_type, version), (fima_client.RESULT, 2), name)
            with self.assertRaises(ValueError, msg=name):
                fima_client.decode_result(payload, version)
            got, _ = received(name, cameras=["front", "rear"])
            self.assertIsInstance(got, fima_client.ProtocolError, name)
            self.assertEqual(got.code, 1, name)  # malformed, as every payload that does not decode
        # the fixed part alone is a whole version 1 RESULT
        r = fima_client.decode_result(frame("bad_payload_result_v2_no_camera.bin")[2], 1)
        self.assertEqual((r.sequence, r.capture_time_ms, r.frame_number, r.camera), (8, 1_700_000_000_517, 78, 1))
        # a version 1 RESULT read as version 2: no camera fields
        with self.assertRaises(ValueError):
            fima_client.decode_result(frame("result_all_groups.bin")[2], 2)
        # a counters group of 40 bytes is not whole: in version 2 the camera fields would be read from it
        with self.assertRaises(ValueError):
            fima_client.decode_result(frame("result_counters_without_skipped_frames.bin")[2], 2)
        payload = frame("result_v2_camera.bin")[2]
        for tail in (b"\x21\x04rear", b"\x02\x00", b"\x02\x21" + b"r" * 33, b"\x02\x02\xc3\x28", b"\x02\x05rear"):
            with self.assertRaises(ValueError, msg=tail):
                fima_client.decode_result(payload[:-6] + tail, 2)
        self.assertEqual(fima_client.decode_result(payload + b"\xaa" * 3, 2).camera_name, "rear")  # later fields

    def test_the_camera_is_one_the_hello_named(self):
        got, _ = received("result_v2_camera.bin", cameras=["front"])  # camera 2 of a reader of one
        self.assertIsInstance(got, fima_client.ProtocolError)
        self.assertEqual(got.code, 1)
        got, _ = received("heartbeat_v2_camera_states.bin", cameras=["a", "b", "c"])  # 2 states of 3
        self.assertIsInstance(got, fima_client.ProtocolError)
        self.assertEqual(got.code, 1)


class FakeServer:
    """One connection on 127.0.0.1: records each frame the client sends (header version, type,
    sequence, payload) and answers the first with answers[0], the second with answers[1], ... (bytes
    to send), until the client closes."""

    def __init__(self, *answers):
        self.listener = socket.create_server(("127.0.0.1", 0))
        self.port = self.listener.getsockname()[1]
        self.answers, self.frames = list(answers), []
        self.thread = threading.Thread(target=self._serve, daemon=True)
        self.thread.start()

    def _serve(self):
        self.listener.settimeout(5)
        conn, _ = self.listener.accept()
        with conn:
            conn.settimeout(5)
            data = bytearray()
            while True:
                while len(data) >= 16 and len(data) >= 20 + struct.unpack_from("<I", data, 8)[0]:
                    version, msg_type, _, n, sequence = struct.unpack_from("<BBHII", data, 4)
                    self.frames.append((version, msg_type, sequence, bytes(data[16:16 + n])))
                    del data[:20 + n]
                    if self.answers:
                        try:
                            conn.sendall(self.answers.pop(0))
                        except OSError:
                            pass
                try:
                    chunk = conn.recv(65536)
                except OSError:
                    return
                if not chunk:
                    return
                data += chunk

    def done(self):
        """The frames the client sent, once it closed."""
        self.thread.join(5)
        self.listener.close()
        return self.frames


SERVER_HELLO_V1 = golden("hello_server_v1.bin")
SERVER_HELLO_V2 = golden("hello_server_v2.bin")
RESULT_V1 = wire(fima_client.RESULT, 1, frame("result_all_groups.bin")[2], 1)
RESULT_V2 = wire(fima_client.RESULT, 1, frame("result_v2_camera.bin")[2], 2)
HEARTBEAT_V2 = wire(fima_client.HEARTBEAT, 2, frame("heartbeat_v2_camera_states.bin")[2], 2)


class Session(unittest.TestCase):
    """connect() against a local server that answers with golden frames: what the client sends and
    what it makes of the answers."""

    def session(self, answers, **options):
        server = FakeServer(*answers)
        self.addCleanup(server.done)
        c = fima_client.connect("127.0.0.1", server.port, timeout=2, name="golden test", **options)
        self.addCleanup(c.close)
        return c, server

    def assert_hello(self, sent, max_version):
        version, msg_type, sequence, payload = sent
        self.assertEqual((version, msg_type, sequence), (max_version, fima_client.HELLO, 0))
        # min 1, max, no capabilities, idle = the timeout, no heartbeat interval, the name
        self.assertEqual(payload, struct.pack("<BBIII", 1, max_version, 0, 2000, 0) + b"\x0bgolden test")

    def test_a_version_1_client(self):
        for cameras in (None, [1]):
            c, server = self.session([SERVER_HELLO_V1, RESULT_V1], max_version=1, cameras=cameras)
            self.assertEqual((c.version, c.cameras, c.server_hello["cameras"]), (1, None, None))
            self.assertEqual((c.server_hello["name"], c.server_hello["capabilities"]), ("fima-reader", 0x07))
            r = next(c.results())
            self.assertEqual((r.sequence, r.camera, r.camera_name, r.payload), (41, 1, None, "ST-042"))
            c.close()
            hello, subscribe = server.done()
            self.assert_hello(hello, 1)
            self.assertEqual(subscribe, (1, fima_client.SUBSCRIBE, 1, struct.pack("<II", 0, 0x7F)))  # 8 bytes

    def test_a_version_1_client_refuses_a_version_2_answer(self):
        with self.assertRaises(fima_client.ProtocolError) as e:
            self.session([SERVER_HELLO_V2], max_version=1)
        self.assertEqual(e.exception.code, 5)

    def test_a_version_2_client_of_camera_2(self):
        c, server = self.session([SERVER_HELLO_V2, RESULT_V2 + HEARTBEAT_V2], cameras=[2])
        self.assertEqual((c.version, c.cameras), (2, ["front", "rear"]))
        self.assertEqual(c.server_hello["capabilities"], 0x3F)
        r = c.receive()
        self.assertIsInstance(r, fima_client.Result)
        self.assertEqual((r.camera, r.camera_name, r.sequence, r.payload), (2, "rear", 7, "DAH-pattern"))
        h = c.receive()
        self.assertEqual(h.camera_states, [fima_client.STATE_READY, fima_client.STATE_FAULT])
        c.close()
        hello, subscribe = server.done()
        self.assert_hello(hello, 2)
        # what subscribe_cameras_v2.bin holds: interval 0, every group, camera 2 only
        self.assertEqual(subscribe, (2, fima_client.SUBSCRIBE, 1, frame("subscribe_cameras_v2.bin")[2]))
        self.assertEqual(len(subscribe[3]), 12)

    def test_every_camera_omits_the_field(self):
        c, server = self.session([SERVER_HELLO_V2, RESULT_V2])
        self.assertEqual(next(c.results()).camera, 2)
        c.close()
        hello, subscribe = server.done()
        self.assert_hello(hello, 2)
        self.assertEqual(subscribe, (2, fima_client.SUBSCRIBE, 1, struct.pack("<II", 0, 0x7F)))

    def test_a_version_2_client_of_a_version_1_server(self):
        c, server = self.session([SERVER_HELLO_V1, RESULT_V1], cameras=[1])
        self.assertEqual((c.version, c.cameras), (1, None))
        r = next(c.results())
        self.assertEqual((r.camera, r.camera_name), (1, None))
        c.close()
        hello, subscribe = server.done()
        self.assert_hello(hello, 2)  # it offered 1-2; the server chose 1
        self.assertEqual(subscribe, (1, fima_client.SUBSCRIBE, 1, struct.pack("<II", 0, 0x7F)))

    def test_a_camera_the_session_does_not_serve(self):
        for answer, cameras, version in ((SERVER_HELLO_V2, [1, 3], 2), (SERVER_HELLO_V1, [2], 1)):
            server = FakeServer(answer)
            self.addCleanup(server.done)
            with self.assertRaises(fima_client.ProtocolError) as e:
                fima_client.connect("127.0.0.1", server.port, timeout=2, cameras=cameras)
            self.assertEqual(e.exception.code, 8)
            hello, error = server.done()  # told with ERROR 8 instead of a SUBSCRIBE
            self.assertEqual(error[:3], (version, fima_client.ERROR, 1))
            self.assertEqual(struct.unpack_from("<H", error[3])[0], 8)

    def test_a_version_2_server_hello_without_its_camera_list(self):
        with self.assertRaises(fima_client.ProtocolError) as e:
            self.session([golden("hello_client_v2.bin")])  # a HELLO of version 2 that lists no camera
        self.assertEqual(e.exception.code, 1)
        self.assertIn("without its camera list", str(e.exception))

    def test_options_are_checked(self):
        for options in (dict(cameras=[]), dict(cameras=[0]), dict(cameras=[33]), dict(cameras=["1"]),
                        dict(cameras=[True]), dict(max_version=0), dict(max_version=3),
                        dict(max_version=1, cameras=[2]), dict(max_version=1, cameras=[1, 2])):
            with self.assertRaises(ValueError, msg=options):
                fima_client.Client("unused", **options)
        self.assertEqual(fima_client.Client("unused", cameras=iter([3, 1, 3])).subscribed_cameras, (1, 3))


if __name__ == "__main__":
    result = unittest.main(exit=False, verbosity=2).result
    if result.testsRun == 0:
        print("no tests ran", file=sys.stderr)
        sys.exit(1)
    sys.exit(0 if result.wasSuccessful() else 1)
