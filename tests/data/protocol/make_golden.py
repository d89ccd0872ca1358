#!/usr/bin/env python3
"""Writes the golden frames (every single-frame file has sequence 0: it is a connection's first)
of docs/protocol.md: a second, independent encoder of the format (the
C++ one is protocol/stream_*.cpp). The files are checked in; tests/protocol/test_stream_golden.cpp
encodes the same messages in C++ and compares byte for byte, and decodes each file.
Run from anywhere: python3 tests/data/protocol/make_golden.py"""
import os
import struct
import zlib

HERE = os.path.dirname(os.path.abspath(__file__))
HELLO, SUBSCRIBE, RESULT, HEARTBEAT, ERROR = 1, 2, 3, 4, 5


def frame(mtype, seq, payload, version=1, flags=0, length=None, magic=b"FIMA", crc=None):
    header = magic + struct.pack("<BBHII", version, mtype, flags, len(payload) if length is None else length, seq)
    body = header + payload
    return body + struct.pack("<I", zlib.crc32(body) if crc is None else crc)


def s8(text):
    b = text.encode("utf-8")
    return struct.pack("<B", len(b)) + b


def s16(text):
    b = text.encode("utf-8")
    return struct.pack("<H", len(b)) + b


def hello(min_v, max_v, caps, idle_ms, hb_ms, name, cameras=None):
    p = struct.pack("<BBIII", min_v, max_v, caps, idle_ms, hb_ms) + s8(name)
    if cameras is not None:  # version 2, the server's HELLO only: the camera count, then each name
        p += struct.pack("<B", len(cameras)) + b"".join(s8(c) for c in cameras)
    return p


def result(seq, t_ms, frame_no, flags, read_by, groups, dropped, skipped, identity=None, pose=None, docking=None,
           quality=None, counters=None, validity=None, timing=None, camera=None):
    p = struct.pack("<IQIHBBII", seq, t_ms, frame_no, flags, read_by, groups, dropped, skipped)
    if identity is not None:
        mask, id_tr, id_bl, text = identity
        p += struct.pack("<Bii", mask, id_tr, id_bl) + s16(text)
    if pose is not None:
        p += struct.pack("<6d", *pose)
    if docking is not None:
        p += struct.pack("<3d", *docking)
    if quality is not None:
        p += struct.pack("<2d", *quality)
    if counters is not None:
        reads, no_reads, dropped_frames, uptime, fps, p50, p99, *later = counters
        p += struct.pack("<IIIIddd", reads, no_reads, dropped_frames, uptime, fps, p50, p99)
        if later:  # skipped_frames, appended to the group after the first release (40 bytes before)
            p += struct.pack("<I", *later)
    if validity is not None:  # group bit 5, added later in version 1
        status, corners, *values = validity
        p += struct.pack("<BB11d", status, corners, *values)
    if timing is not None:  # group bit 6, added later in version 1: state, clock, age, send time
        p += struct.pack("<HBIQ", *timing)
    if camera is not None:  # version 2: after the groups, the camera's number and name
        number, camera_name = camera
        p += struct.pack("<B", number) + s8(camera_name)
    return p


FULL_RESULT = result(41, 1_700_000_000_123, 1234, 0x0F, 1, 0x1F, 3, 0,
                     identity=(0x0B, 134, 479, "ST-042"),
                     pose=(12.5, -3.25, 250.0, 10.0, -20.0, 30.0),
                     docking=(400.0, -15.0, 2.5),
                     quality=(0.42, 12.5),
                     counters=(1000, 20, 2, 3600, 59.5, 14.25, 22.75, 7))

# Version 2 (several cameras): a RESULT of camera 2 of two, its counters group whole (44 bytes)
V2_COUNTERS = (7, 1, 0, 3, 60.0, 5.5, 9.25, 2)
V2_RESULT_FIELDS = dict(identity=(0x0F, 134, 479, "DAH-pattern"), counters=V2_COUNTERS)
V2_RESULT = result(7, 1_700_000_000_500, 77, 0x07, 1, 0x11, 0, 0, **V2_RESULT_FIELDS, camera=(2, "rear"))

GOLDEN = {
    # valid frames
    "hello_client_v1.bin": frame(HELLO, 0, hello(1, 1, 0, 5000, 0, "fima-stream-client")),
    "hello_server_v1.bin": frame(HELLO, 0, hello(1, 1, 0x07, 15000, 1000, "fima-reader")),
    "hello_client_v3_trailing_fields.bin": frame(HELLO, 0, hello(1, 3, 0x100, 5000, 0, "future") + b"\x01\x02\x03\x04",
                                                  version=3),
    "subscribe_all_groups_10hz.bin": frame(SUBSCRIBE, 0, struct.pack("<II", 100, 0x1F)),
    "subscribe_unknown_group_bits.bin": frame(SUBSCRIBE, 0, struct.pack("<II", 0, 0xFFFFFF03)),
    "result_all_groups.bin": frame(RESULT, 0, FULL_RESULT),
    "result_no_pattern_quality_only.bin": frame(RESULT, 0, result(42, 1_700_000_000_140, 1235, 0, 0, 0x08, 0, 5,
                                                                  quality=(0.0, 9.75))),
    "result_counters_without_skipped_frames.bin": frame(RESULT, 0, result(45, 3, 4, 0, 0, 0x10, 0, 0,
                                                                          counters=(5, 6, 1, 60, 30.0, 4.5, 9.0))),
    "result_identity_utf8_payload.bin": frame(RESULT, 0, result(43, 1_700_000_000_157, 1236, 0x01, 2, 0x01, 0, 0,
                                                                identity=(0x05, -1, -1, "Dock ü-7 ✓"))),
    "result_validity_group.bin": frame(RESULT, 0, result(46, 1_700_000_000_200, 1240, 0x01, 3, 0x20, 0, 0,
                                                         validity=(6, 8, 0.25, 0.3, 1.75, 1.5, 1.25, 0.125,
                                                                   3.5, 4.25, 0.625, 41.0, 9.5))),
    # ready, clock synchronised, captured 23 ms before it was sent at 86 400 000 ms on the monotonic clock
    "result_timing_group.bin": frame(RESULT, 0, result(47, 1_700_000_000_300, 1241, 0x01, 1, 0x40, 2, 0,
                                                       timing=(0x01, 1, 23, 86_400_000))),
    "result_newer_group_and_trailing_bytes.bin": frame(RESULT, 0, result(44, 1, 2, 0x01, 1, 0x81, 0, 0,
                                                                         identity=(0x03, 7, 8, "X")) + b"\xAA" * 12),
    "heartbeat.bin": frame(HEARTBEAT, 0, struct.pack("<QQ", 1_700_000_001_000, 17)),
    # the reader state, appended to HEARTBEAT later in version 1: fault | image degraded
    "heartbeat_reader_state.bin": frame(HEARTBEAT, 0, struct.pack("<QQH", 1_700_000_002_000, 0, 0x0A)),
    # ... and the clocks appended after it: ready, clock not synchronised, sent at 86 400 500 ms
    "heartbeat_clocks.bin": frame(HEARTBEAT, 0, struct.pack("<QQHBQ", 1_700_000_003_000, 4, 0x01, 2, 86_400_500)),
    "error_malformed_frame.bin": frame(ERROR, 0, struct.pack("<H", 1) + s16("bad magic (not a FIMA frame)")),
    "extension_type_0x80_skipped.bin": frame(0x80, 0, b"vendor data"),
    "empty_payload_extension_0xff.bin": frame(0xFF, 0, b""),
    # version 2 (several cameras): the header's version is 2, the payloads carry the camera fields
    "hello_server_v2.bin": frame(HELLO, 0, hello(1, 2, 0x3F, 15000, 1000, "fima-reader", cameras=("front", "rear")),
                                 version=2),
    "hello_client_v2.bin": frame(HELLO, 0, hello(1, 2, 0, 5000, 0, "amr-7"), version=2),  # a client's: no list
    "subscribe_cameras_v2.bin": frame(SUBSCRIBE, 0, struct.pack("<III", 0, 0x7F, 0x00000002), version=2),
    "result_v2_camera.bin": frame(RESULT, 0, V2_RESULT, version=2),
    # reader state ready, clock synchronised, sent at 123 456 ms; then 2 cameras: 1 ready, 2 faulted
    "heartbeat_v2_camera_states.bin": frame(HEARTBEAT, 0, struct.pack("<QQHBQ", 1_700_000_001_000, 0, 0x0001, 1, 123456)
                                            + struct.pack("<BHH", 2, 0x0001, 0x0002), version=2),
    # a whole session from the server's side: HELLO, RESULT, HEARTBEAT, in sequence
    "stream_server_session.bin": frame(HELLO, 0, hello(1, 1, 0x07, 15000, 1000, "fima-reader"))
    + frame(RESULT, 1, FULL_RESULT) + frame(HEARTBEAT, 2, struct.pack("<QQ", 1_700_000_001_000, 17)),
    # malformed frames: the decoder refuses each (the expected error is in the test's table)
    "malformed_bad_magic.bin": frame(HEARTBEAT, 0, struct.pack("<QQ", 0, 0), magic=b"FIMB"),
    "malformed_bad_crc.bin": frame(HEARTBEAT, 0, struct.pack("<QQ", 0, 0), crc=0xDEADBEEF),
    "malformed_huge_length.bin": frame(RESULT, 0, b"", length=0xFFFFFFF0)[:16],
    "malformed_unknown_core_type.bin": frame(0x06, 0, b""),
    "malformed_type_zero.bin": frame(0x00, 0, b""),
    "malformed_version_zero.bin": frame(HEARTBEAT, 0, struct.pack("<QQ", 0, 0), version=0),
    "malformed_nonzero_flags.bin": frame(HEARTBEAT, 0, struct.pack("<QQ", 0, 0), flags=1),
    "malformed_sequence_gap.bin": frame(HEARTBEAT, 0, struct.pack("<QQ", 0, 0))
    + frame(HEARTBEAT, 2, struct.pack("<QQ", 0, 0)),
    "malformed_first_sequence_not_zero.bin": frame(HEARTBEAT, 5, struct.pack("<QQ", 0, 0)),
    "truncated_header.bin": frame(HEARTBEAT, 0, struct.pack("<QQ", 0, 0))[:10],
    "truncated_payload.bin": frame(HEARTBEAT, 0, struct.pack("<QQ", 0, 0))[:25],
    # frames that decode but whose payload does not
    "bad_payload_result_too_short.bin": frame(RESULT, 0, FULL_RESULT[:20]),
    "bad_payload_result_nan_pose.bin": frame(RESULT, 0, result(1, 1, 1, 0x03, 1, 0x02, 0, 0,
                                                               pose=(float("nan"), 0, 0, 0, 0, 0))),
    "bad_payload_result_payload_overruns.bin": frame(RESULT, 0, result(1, 1, 1, 0x01, 1, 0x01, 0, 0)
                                                     + struct.pack("<BiiH", 0, 1, 2, 200) + b"short"),
    "bad_payload_result_invalid_utf8.bin": frame(RESULT, 0, result(1, 1, 1, 0x01, 1, 0x01, 0, 0)
                                                 + struct.pack("<BiiH", 0, 1, 2, 2) + b"\xC3\x28"),
    "bad_payload_hello_version_range.bin": frame(HELLO, 0, hello(2, 1, 0, 0, 0, "x")),
    "bad_payload_subscribe_interval.bin": frame(SUBSCRIBE, 0, struct.pack("<II", 3_600_001, 0x1F)),
    # version 2: a RESULT of camera 0 (cameras are numbered from 1), and one without its camera fields
    "bad_payload_result_v2_camera_zero.bin": frame(RESULT, 0, result(7, 1_700_000_000_500, 77, 0x07, 1, 0x11, 0, 0,
                                                                     **V2_RESULT_FIELDS, camera=(0, "rear")),
                                                   version=2),
    "bad_payload_result_v2_no_camera.bin": frame(RESULT, 0, result(8, 1_700_000_000_517, 78, 0, 0, 0, 0, 0), version=2),
}

if __name__ == "__main__":
    for name, data in GOLDEN.items():
        with open(os.path.join(HERE, name), "wb") as f:
            f.write(data)
    print(f"wrote {len(GOLDEN)} files to {HERE}")
