#!/usr/bin/env python3
"""Writes the hand-made seeds of the Modbus, HTTP, settings, bounded JSON and fleet registry fuzz targets into
OUT/<target>/.

The checked-in corpus (tests/fuzz/corpus/) is these seeds plus what the fuzzer found, minimised with
libFuzzer's -merge=1 (tests/fuzz/README.md). The stream decoder's seeds are tests/data/protocol's
golden frames, the image decoder's small images of each format OpenCV reads here.
Usage: tests/fuzz/make_seeds.py OUT
"""
import json
import os
import struct
import sys

out = sys.argv[1]


def write(target, name, data):
    os.makedirs(os.path.join(out, target), exist_ok=True)
    if isinstance(data, str):
        data = data.encode()
    with open(os.path.join(out, target, name), "wb") as f:
        f.write(data)


# ---- Modbus TCP ADUs: MBAP (transaction, protocol 0, length, unit) + PDU
def adu(tid, pdu, unit=1):
    return struct.pack(">HHHB", tid, 0, len(pdu) + 1, unit) + pdu


mb = {
    "read_input_result": adu(1, struct.pack(">BHH", 4, 0, 77)),
    "read_holding_control": adu(2, struct.pack(">BHH", 3, 100, 4)),
    "write_light_on": adu(3, struct.pack(">BHH", 6, 102, 1)),
    "write_trigger": adu(4, struct.pack(">BHH", 6, 100, 1)),
    "write_ack": adu(5, struct.pack(">BHH", 6, 101, 1)),
    "write_multiple_control": adu(6, struct.pack(">BHHB", 0x10, 100, 4, 8) + struct.pack(">HHHH", 1, 1, 0, 2)),
    "write_bad_value": adu(7, struct.pack(">BHH", 6, 102, 7)),
    "read_outside_map": adu(8, struct.pack(">BHH", 4, 200, 10)),
    "read_too_many": adu(9, struct.pack(">BHH", 3, 0, 126)),
    "device_id_basic": adu(10, struct.pack(">B", 0x2B) + b"\x0e\x01\x00"),
    "device_id_object": adu(16, struct.pack(">B", 0x2B) + b"\x0e\x04\x02"),
    "diagnostics_echo": adu(17, struct.pack(">BH", 0x08, 0) + b"\xa5\x37"),
    "diagnostics_restart": adu(18, struct.pack(">BH", 0x08, 1) + b"\x00\x00"),
    "read_one_byte_long": adu(19, struct.pack(">BHHB", 4, 0, 10, 0)),
    "unknown_function": adu(20, struct.pack(">B", 0x41) + b"\x00\x01"),
    "read_coils": adu(11, struct.pack(">BHH", 1, 0, 8)),
    "rw_multiple": adu(12, struct.pack(">BHHHHB", 0x17, 0, 2, 100, 1, 2) + b"\x00\x01"),
    "write_multiple_count_mismatch": adu(13, struct.pack(">BHHB", 0x10, 100, 2, 2) + b"\x00\x01"),
    "half_request": adu(14, struct.pack(">BHH", 4, 0, 10))[:9],
    "huge_length": struct.pack(">HHHB", 15, 0, 0xFFFF, 1) + b"\x04\x00\x00",
}
mb["pipelined"] = mb["read_input_result"] + mb["write_light_on"] + mb["read_holding_control"]
for name, data in mb.items():
    write("fuzz_modbus_request", name, data)

# ---- HTTP: the first byte picks the store (even: a first start; odd: an admin whose session
# cookie and CSRF token "@S" and "@C" stand for)
FRESH, ADMIN = b"\x00", b"\x01"
AUTH = "Cookie: fima_session=@S; fima_csrf=@C\r\nX-CSRF-Token: @C\r\n"


def req(method, target, body=b"", headers="", ctype="application/json"):
    if isinstance(body, str):
        body = body.encode()
    head = f"{method} {target} HTTP/1.1\r\nHost: reader\r\n{headers}"
    if body or method in ("POST", "PUT"):
        head += f"Content-Type: {ctype}\r\nContent-Length: {len(body)}\r\n"
    return head.encode() + b"\r\n" + body


cal = {"format": "fima-calibration/1", "image_size": {"width": 1280, "height": 720},
       "camera_matrix": [[1000, 0, 640], [0, 1000, 360], [0, 0, 1]], "distortion": [-0.1, 0.05, 0, 0, 0],
       "rms_px": 0.21}
config = {"format": "fima-config/1", "settings": {"camera.fps": 30},
          "calibrations": [{"name": "bench", "active": True, "calibration": cal}],
          "markers": [{"payload": "DOCK-1", "name": "dock"}]}
http = {
    "get_root": FRESH + req("GET", "/"),
    "auth_state": FRESH + req("GET", "/api/auth/state"),
    "setup": FRESH + req("POST", "/api/auth/setup", json.dumps({"user": "admin", "password": "correct horse"})),
    "login_wrong": FRESH + req("POST", "/api/auth/login", json.dumps({"user": "admin", "password": "nope nope"})),
    "login": ADMIN + req("POST", "/api/auth/login", json.dumps({"user": "admin", "password": "correct horse"})),
    "head_status": ADMIN + req("HEAD", "/api/status", headers=AUTH),
    "settings_get": ADMIN + req("GET", "/api/settings", headers=AUTH),
    "settings_put": ADMIN + req("PUT", "/api/settings", json.dumps({"camera.fps": 30, "light.mode": "on"}), AUTH),
    "settings_put_bad": ADMIN + req("PUT", "/api/settings", '{"camera.fps": 1e400}', AUTH),
    "settings_reset": ADMIN + req("DELETE", "/api/settings/camera.fps", headers=AUTH),
    "settings_no_session": ADMIN + req("PUT", "/api/settings", json.dumps({"camera.fps": 30})),
    "users_add": ADMIN + req("POST", "/api/users", json.dumps({"user": "op", "password": "viewer-pass",
                                                               "role": "viewer"}), AUTH),
    "password": ADMIN + req("PUT", "/api/users/admin/password", json.dumps({"password": "new password"}), AUTH),
    "calibration_upload": ADMIN + req("POST", "/api/calibrations?name=bench", json.dumps(cal), AUTH),
    "markers_add": ADMIN + req("POST", "/api/markers", json.dumps({"payload": "DOCK-2", "name": "two"}), AUTH),
    "markers_import": ADMIN + req("POST", "/api/markers/import", "DOCK-3,three\nDOCK-4,four,\"a, note\"\n", AUTH,
                                  "text/csv"),
    "marker_svg": ADMIN + req("GET", "/api/generate/marker?payload=DOCK-1&size_mm=20&format=svg", headers=AUTH),
    "restore": ADMIN + req("POST", "/api/config/restore", json.dumps(config), AUTH),
    "backup": ADMIN + req("GET", "/api/config/backup", headers=AUTH),
    "events": ADMIN + req("GET", "/api/events?level=info&limit=5", headers=AUTH),
    "wizard_start": ADMIN + req("POST", "/api/calibration/wizard/start", json.dumps({"board": "charuco:5x4"}), AUTH),
    "wizard_upload_png": ADMIN + req("POST", "/api/calibration/wizard/upload?name=v",
                                     open(sys.argv[2], "rb").read() if len(sys.argv) > 2 else b"\x89PNG", AUTH,
                                     "image/png"),
    "pipelined": ADMIN + req("GET", "/api/auth/state") + req("GET", "/api/markers", headers=AUTH)
    + req("GET", "/api/settings", headers=AUTH + "Connection: close\r\n"),
    "chunked": ADMIN + (f"PUT /api/settings HTTP/1.1\r\nHost: reader\r\n{AUTH}Content-Type: application/json\r\n"
                        "Transfer-Encoding: chunked\r\n\r\n5\r\n{\"cam\r\n0\r\n\r\n").encode(),
    # One Content-Length past every route's limit (req()'s own would make it two: a 400).
    "too_large": ADMIN + (f"PUT /api/settings HTTP/1.1\r\nHost: reader\r\n{AUTH}Content-Type: application/json\r\n"
                          "Content-Length: 99999999\r\n\r\n").encode(),
    "upgrade": ADMIN + req("GET", "/api/live", headers=AUTH + "Connection: Upgrade\r\nUpgrade: websocket\r\n"
                           "Sec-WebSocket-Version: 13\r\nSec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\n"),
    "dotdot": FRESH + req("GET", "/%2e%2e/etc/passwd"),
    "garbage": FRESH + b"\x16\x03\x01\x02\x00\x01\x00\x01\xfc\x03\x03",
    "bad_version": FRESH + b"GET / HTTP/9.9\r\n\r\n",
    "long_header": FRESH + b"GET / HTTP/1.1\r\nX: " + b"a" * 17000 + b"\r\n\r\n",
}
for name, data in http.items():
    write("fuzz_http_request", name, data)

# ---- settings and configuration JSON
settings = {
    "settings_map": {"camera.fps": 30, "camera.exposure_us": 2000, "light.mode": "strobe", "web.port": 8080},
    "ports_clash": {"web.port": 1502, "modbus.port": 1502},
    "wrong_types": {"camera.fps": 30.0, "light.mode": 3, "log.level": None},
    "unknown_key": {"camera.fpz": 30},
    "calibration": cal,
    "config": config,
    "config_two_active": dict(config, calibrations=[{"name": "a", "active": True, "calibration": cal},
                                                    {"name": "b", "active": True, "calibration": cal}]),
    "config_duplicate_marker": dict(config, markers=[{"payload": "A-1"}, {"payload": "A-1"}]),
}
for name, doc in settings.items():
    write("fuzz_settings_json", name, json.dumps(doc))
write("fuzz_settings_json", "deep_nesting", "[" * 2000 + "]" * 2000)

# ---- JSON from outside through fima::parseBoundedJson: the first byte picks the limits (even:
# the defaults, depth 64; odd: small ones, depth 1 + (byte >> 1) % 16, 1 + byte % 256 values,
# strings of byte % 32 bytes)
DEFAULT, SMALL = b"\x00", b"\x0b"  # 0x0b: depth 6, 12 values, strings of 11 bytes
bounded = {
    "calibration": DEFAULT + json.dumps(cal).encode(),
    "config": DEFAULT + json.dumps(config).encode(),
    "calibration_body": DEFAULT + json.dumps({"name": "bench", "calibration": cal, "activate": True}).encode(),
    "scalars": DEFAULT + b'[null, true, false, 0, -0, -0.0, 1e308, 18446744073709551615, -9223372036854775808, '
                         b'1.5e-320, "", "\\u00e9\\ud83d\\ude00\\n\\"\\\\\\/"]',
    "duplicate_keys": DEFAULT + b'{"a": 1, "a": [2], "b": {"a": {}}}',
    "depth_64": DEFAULT + b"[" * 64 + b"]" * 64,
    "depth_65": DEFAULT + b"[" * 65 + b"]" * 65,
    "objects_65": DEFAULT + b'{"a":' * 64 + b"{}" + b"}" * 64,
    "deep_100000": DEFAULT + b"[" * 100000,
    "deep_in_calibration": DEFAULT + json.dumps({"name": "x", "calibration": dict(cal, extra="@")}).encode()
    .replace(b'"@"', b"[" * 1000 + b"]" * 1000),
    "malformed": DEFAULT + b'{"a": [1, 2,, 3]',
    "trailing": DEFAULT + b"[1] [2]",
    "comment": DEFAULT + b"// no\n[1]",
    "bad_utf8": DEFAULT + b'["\xff\xfe"]',
    "overflow": DEFAULT + b"[1e999]",
    "small_ok": SMALL + b'{"ab": [1, 2, {"c": "short"}]}',
    "small_deep": SMALL + b"[[[[[[[1]]]]]]]",
    "small_many": SMALL + b"[1,2,3,4,5,6,7,8,9,10,11,12,13]",
    "small_long_string": SMALL + b'["twelve bytes"]',
    "small_long_key": SMALL + b'{"twelve bytes": 1}',
}
for name, data in bounded.items():
    write("fuzz_bounded_json", name, data)

# ---- the fleet's registry document (server/fleet/fleet_registry.hpp, docs/fleet.md "Fleet registry")
def fleet_doc(version, markers, fmt="fima-fleet-registry/1"):
    doc = {"version": version, "markers": markers}
    if fmt is not None:
        doc["format"] = fmt
    return json.dumps(doc)


stations = [{"payload": "ST-001", "name": "Press line 3, bay 1", "note": ""},
            {"payload": "ST-002", "name": "Charger 2", "note": "left of the door\nsecond line"},
            {"payload": "DAH-pattern"}]
fleet = {
    "good": fleet_doc("2024-05-01.2", stations),
    "empty_list": fleet_doc("cleared", []),
    "no_format": fleet_doc("v1", stations[:1], None),
    "backup": json.dumps(dict(config, version="from reader 7")),
    "markers_list": json.dumps({"version": "v3", "markers": [dict(stations[0], created_ms=1, updated_ms=2,
                                                                  ids=[134, 479])],
                                "id_count": 2023, "collisions": [], "size_mm": 50}),
    "utf8": fleet_doc("v\u00e9", [{"payload": "Station \u00e9\ud83d\ude00", "name": "\u00fcber"}]),
    "duplicate": fleet_doc("v1", [stations[0], stations[1], stations[0]]),
    "no_version": json.dumps({"markers": stations}),
    "version_number": json.dumps({"version": 7, "markers": stations}),
    "version_long": fleet_doc("v" * 65, stations),
    "bad_format": fleet_doc("v1", stations, "fima-calibration/1"),
    "unknown_field": fleet_doc("v1", [{"payload": "ST-1", "nmae": "typo"}]),
    "payload_number": fleet_doc("v1", [{"payload": 42}]),
    "payload_empty": fleet_doc("v1", [{"payload": ""}]),
    "payload_nul": fleet_doc("v1", [{"payload": "ST\u0000"}]),
    "payload_long": fleet_doc("v1", [{"payload": "p" * 256}]),
    "name_long": fleet_doc("v1", [{"payload": "ST-1", "name": "n" * 201}]),
    "too_deep": '{"version": "1", "markers": [], "x": ' + "[" * 9 + "]" * 9 + "}",
    "many": fleet_doc("many", [{"payload": f"S{i}"} for i in range(300)]),
    "malformed": '{"version": "1", "markers": [',
    "not_object": "[1, 2]",
    "empty": "",
}
for name, data in fleet.items():
    write("fuzz_fleet_registry", name, data)
