#!/usr/bin/python3
"""dock_client: an AMR controller's loop over a FiMa-Reader's results (docs/protocol.md §8.1),
with the installed module (python3-fima-client). Prints one line per RESULT.
    dock_client.py HOST [PORT [COUNT]]     COUNT results, then exit 0 (default 0: for ever)"""
import itertools
import sys

import fima_client


def main(argv):
    try:
        host = argv[1]
        port = int(argv[2]) if len(argv) > 2 else fima_client.DEFAULT_PORT
        count = int(argv[3]) if len(argv) > 3 else 0
        if len(argv) > 4 or not 0 < port < 65536 or count < 0:
            raise ValueError
    except (IndexError, ValueError):
        print("usage: dock_client.py HOST [PORT [COUNT]]", file=sys.stderr)
        return 2
    c = fima_client.connect(host, port,
                            timeout=3,          # no frame for 3 s: the reader is gone
                            max_age_ms=200,     # older on arrival: not handed over
                            reconnect=True,     # not there or lost: connect again, with back-off
                            name="dock_client.py example")
    results = c.results()                       # heartbeats are handled inside
    for r in itertools.islice(results, count or None):
        if r.dropped:
            print(f"{r.dropped} results lost (reading too slowly)", file=sys.stderr)
        if r.timing is None or not r.timing.ready or r.timing.fault:
            print(f"#{r.sequence} reader not ready or faulted: stop")
        elif r.docking_valid:
            d = r.docking
            print(f"#{r.sequence} '{r.payload}' dock x {d.x_mm:.1f} mm y {d.y_mm:.1f} mm "
                  f"theta {d.theta_deg:.2f} deg, {r.timing.arrival_age_ms:.0f} ms old")
        else:
            print(f"#{r.sequence} no valid docking pose ({'pattern seen' if r.pattern_seen else 'no pattern'})")
        sys.stdout.flush()
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
