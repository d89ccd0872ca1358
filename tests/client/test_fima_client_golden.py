"""The Python client's decoder against the golden frames of tests/data/protocol (written by an
independent encoder, make_golden.py): every field as the C++ golden test reads it. Standard
library only; run by ctest (client.PythonGolden)."""

import os
import socket
import struct
import sys
import unittest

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


def received(name, **options):
    """What Client.receive() does with the one frame of a golden file as the next thing the server
    sent, the connection closing after it: the Result, or the exception."""
    c = fima_client.Client("unused", timeout=2, **options)
    with open(os.path.join(GOLDEN, name), "rb") as f:
        data = f.read()
    c._buffer = bytearray(data)
    c._recv_seq = struct.unpack_from("<I", data, 12)[0]
    ours, theirs = socket.socketpair()
    theirs.close()
    c._sock = ours
    c._heartbeat_every = None  # what open() sets up after the HELLO exchange
    c._delay = fima_client._ArrivalDelay()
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
        h = fima_client.decode_heartbeat(frame("heartbeat_reader_state.bin")[2])
        self.assertEqual(h.reader_state, fima_client.STATE_FAULT | fima_client.STATE_IMAGE_DEGRADED)
        h = fima_client.decode_heartbeat(frame("heartbeat_clocks.bin")[2])
        self.assertEqual((h.reader_state, h.clock, h.sent_mono_ms), (1, "not_synchronised", 86_400_500))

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

    def test_arrival_delay(self):
        d = fima_client._ArrivalDelay()
        self.assertEqual(d.observe(1000, 5_001_000.4), 0.0)
        self.assertAlmostEqual(d.observe(1048, 5_001_048.4 + 700), 700.0, delta=0.1)


if __name__ == "__main__":
    result = unittest.main(exit=False, verbosity=2).result
    if result.testsRun == 0:
        print("no tests ran", file=sys.stderr)
        sys.exit(1)
    sys.exit(0 if result.wasSuccessful() else 1)
