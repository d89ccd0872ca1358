#!/usr/bin/python3
"""The fleet on one broker: N `fima serve` readers publishing to one mosquitto (issue 27, docs/fleet.md).

Starts Debian's mosquitto on a free loopback port (no persistence), then N readers, each with its
own temporary store (mqtt.node_id reader-K, camera.fps as given) on the simulated camera with
`--mqtt mqtt://127.0.0.1:PORT`; one `mosquitto_sub` on the whole tree counts what the broker
delivers (topic and payload length of every message, `-F '%t %l'`). After a warm-up it measures,
over the window, the fleet's messages and bytes a second by message type, and the broker's CPU
(utime + stime from /proc, as a share of one core) and resident memory; then it stops the readers
(SIGTERM: each sends its DDEATHs and NDEATH) and the broker.

The broker's work grows with the messages it routes, so the figures are extrapolated linearly to
40 and 400 readers (said as such: a real broker also pays per connection and per subscriber, and
one subscriber is measured here). The readers share this machine's cores with the broker, so
keep N * fps small (the default, 10 readers at 10 fps, is 100 frames a second in all).

Usage: bench/fleet_bench.py [--fima build/app/fima] [--readers 10] [--fps 10] [--seconds 30]
                            [--mode sparkplug|json] [--report FILE]
"""

import argparse
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.abspath(os.path.join(HERE, ".."))
sys.path.insert(0, os.path.join(ROOT, "tests", "soak"))
import soakload as sl  # noqa: E402

TICKS = os.sysconf("SC_CLK_TCK")


def cpu_seconds(pid):
    with open(f"/proc/{pid}/stat") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / TICKS  # utime, stime (fields 14, 15)


def port_open(port):
    try:
        with socket.create_connection(("127.0.0.1", port), timeout=1):
            return True
    except OSError:
        return False


def rss_mb(pid):
    with open(f"/proc/{pid}/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    return 0.0


class Counter:
    """mosquitto_sub's lines, counted by message type (the Sparkplug verb or the JSON topic's leaf)."""

    def __init__(self, port, topic):
        self.proc = subprocess.Popen(["mosquitto_sub", "-h", "127.0.0.1", "-p", str(port), "-t", topic, "-F", "%t %l"],
                                     stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
        self.lock = threading.Lock()
        self.by_type = {}  # type -> [messages, bytes]
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    @staticmethod
    def kind(topic):
        parts = topic.split("/")
        if parts[0] == "spBv1.0" and len(parts) >= 3:
            return parts[2]  # NBIRTH, DBIRTH, DDATA, ...
        return parts[-1]  # JSON mode: status, result, ...

    def _run(self):
        for line in self.proc.stdout:
            topic, _, length = line.rstrip("\n").rpartition(" ")
            try:
                n = int(length)
            except ValueError:
                continue
            with self.lock:
                entry = self.by_type.setdefault(self.kind(topic), [0, 0])
                entry[0] += 1
                entry[1] += n

    def snapshot(self):
        with self.lock:
            return {k: list(v) for k, v in self.by_type.items()}

    def stop(self):
        self.proc.terminate()
        self.proc.wait(timeout=10)


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--fima", default=os.path.join(ROOT, "build", "app", "fima"))
    p.add_argument("--readers", type=int, default=10)
    p.add_argument("--fps", type=int, default=10)
    p.add_argument("--seconds", type=float, default=30.0, help="the measured window")
    p.add_argument("--warmup", type=float, default=10.0)
    p.add_argument("--mode", choices=["sparkplug", "json"], default="sparkplug")
    p.add_argument("--report", help="also write the Markdown report here")
    a = p.parse_args()
    if not shutil.which("mosquitto") and not os.path.exists("/usr/sbin/mosquitto"):
        sys.exit("fleet_bench: mosquitto is missing (packaging/install-deps.sh installs it)")
    mosquitto = shutil.which("mosquitto") or "/usr/sbin/mosquitto"
    fima = os.path.abspath(a.fima)

    work = tempfile.mkdtemp(prefix="fima-fleet-")
    port = sl.free_port()
    conf = os.path.join(work, "mosquitto.conf")
    with open(conf, "w") as f:
        f.write(f"listener {port} 127.0.0.1\nallow_anonymous true\npersistence false\nlog_dest none\n"
                "max_queued_messages 10000\n")
    broker = subprocess.Popen([mosquitto, "-c", conf], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    readers, counter = [], None
    try:
        sl.wait_until(lambda: port_open(port), 10, "mosquitto listens")
        counter = Counter(port, "spBv1.0/#" if a.mode == "sparkplug" else "fima/#")
        for k in range(1, a.readers + 1):
            folder = os.path.join(work, f"reader-{k}")
            os.mkdir(folder)
            db = os.path.join(folder, "fima.db")
            for key, value in (("camera.fps", str(a.fps)), ("mqtt.node_id", f"reader-{k}"), ("mqtt.mode", a.mode)):
                subprocess.run([fima, "config", "set", key, value, "--db", db], check=True, capture_output=True)
            readers.append(sl.Server(fima, folder, "--mqtt", f"mqtt://127.0.0.1:{port}", db=db, camera="sim"))
        for r in readers:
            r.wait_ready()
        time.sleep(a.warmup)
        c0, t0, s0 = cpu_seconds(broker.pid), time.monotonic(), counter.snapshot()
        reader_cpu0 = sum(cpu_seconds(r.pid) for r in readers)
        time.sleep(a.seconds)
        c1, t1, s1 = cpu_seconds(broker.pid), time.monotonic(), counter.snapshot()
        reader_cpu1 = sum(cpu_seconds(r.pid) for r in readers)
        broker_rss = rss_mb(broker.pid)
    finally:
        for r in readers:
            if r.proc.poll() is None:
                r.stop(signal.SIGTERM, timeout=20)
            r.close()
        if counter:
            time.sleep(1)  # the DDEATHs and NDEATHs of the stop
            counter.stop()
        broker.terminate()
        broker.wait(timeout=10)

    span = t1 - t0
    rows = []
    total_msgs = total_bytes = 0
    for kind in sorted(set(s1) | set(s0)):
        m = s1.get(kind, [0, 0])[0] - s0.get(kind, [0, 0])[0]
        b = s1.get(kind, [0, 0])[1] - s0.get(kind, [0, 0])[1]
        total_msgs += m
        total_bytes += b
        if m:
            rows.append(f"| {kind} | {m / span:.1f} | {b / span / 1024:.1f} | {b / m:.0f} |")
    broker_share = (c1 - c0) / span
    per_msg_us = 1e6 * (c1 - c0) / total_msgs if total_msgs else float("nan")
    rate = total_msgs / span
    lines = [f"Fleet bench: {a.readers} readers ({a.mode}, simulated camera at {a.fps} fps each, the default "
             f"rate limit), one mosquitto, one subscriber on the whole tree; {span:.0f} s measured after "
             f"{a.warmup:.0f} s.", "",
             "| messages | per second (fleet) | kB/s | bytes each |", "|---|---|---|---|", *rows,
             f"| all | {rate:.1f} | {total_bytes / span / 1024:.1f} | {total_bytes / max(total_msgs, 1):.0f} |", "",
             f"Per reader: {rate / a.readers:.1f} messages/s, {total_bytes / span / a.readers / 1024:.2f} kB/s. "
             f"Broker: {100 * broker_share:.1f} % of one core ({per_msg_us:.0f} us a message in and out), "
             f"{broker_rss:.1f} MB resident. The readers: {100 * (reader_cpu1 - reader_cpu0) / span / a.readers:.1f} "
             f"% of a core each.", "",
             "| readers | messages/s | kB/s | broker CPU (share of one core, linear) |", "|---|---|---|---|"]
    for n in (a.readers, 40, 400):
        f = n / a.readers
        lines.append(f"| {n}{' (measured)' if n == a.readers else ' (extrapolated)'} | {rate * f:.0f} | "
                     f"{total_bytes / span * f / 1024:.0f} | {100 * broker_share * f:.1f} % |")
    report = "\n".join(lines) + "\n"
    print(report)
    if a.report:
        with open(a.report, "w") as f:
            f.write(report)
    shutil.rmtree(work, ignore_errors=True)
    return 0 if total_msgs else 1


if __name__ == "__main__":
    sys.exit(main())
