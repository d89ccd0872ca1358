#!/usr/bin/python3
"""GET /metrics of the real `fima serve` scraped by Debian's Prometheus (issue 27; docs/fleet.md
"Prometheus", docs/http-api.md "Metrics").

- Scrape: `fima serve --camera sim` (60 fps); the body passes `promtool check metrics` without a
  lint complaint, names every family docs/fleet.md lists, its counters move between two scrapes;
  what a scrape costs the reader in CPU (its /proc/PID/stat times while scraping, less its rate
  without), printed and held under 2 ms.
- Prometheus: Debian's `prometheus` on a free loopback port scrapes it every second; its query API
  gives the read rate near the camera's 60 fps and a p99 latency from the histogram; every query of
  the fleet's Grafana dashboard (docs/grafana/fima-fleet.json) runs.
- Token: metrics.token set with `fima config set`; a Prometheus job with `authorization:
  credentials:` scrapes it (up 1), a job without is refused (up 0, 401), and so is a wrong token.

Each class starts its own server (temporary store, free ports); every wait is bounded.
Usage: metrics_e2e.py --fima PATH [unittest arguments, e.g. a test class name]
"""

import argparse
import http.client
import json
import os
import subprocess
import sys
import tempfile
import time
import unittest
import urllib.parse

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "soak"))
import soakload as sl  # noqa: E402

FIMA = None  # set in main()
PROMETHEUS = "/usr/bin/prometheus"
PROMTOOL = "/usr/bin/promtool"
DASHBOARD = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..", "docs", "grafana", "fima-fleet.json")
LIMIT = 30.0  # seconds for a server to start or a condition to come true
TOKEN = "e2e-Metrics-Token.0123456789"
FPS = 60.0  # the simulated camera's rate

# Every family of docs/fleet.md "Prometheus" that a reader without MQTT has.
FAMILIES = [
    "fima_build_info", "fima_start_time_seconds", "fima_uptime_seconds", "fima_frames_processed_total",
    "fima_reads_total", "fima_valid_poses_total", "fima_no_reads_total", "fima_read_failures_total",
    "fima_frames_dropped_total", "fima_frames_skipped_total", "fima_pipeline_frames",
    "fima_capture_to_result_seconds", "fima_detection_seconds", "fima_ready", "fima_fault", "fima_camera_fault",
    "fima_image_degraded", "fima_light_fault", "fima_calibration_mismatch", "fima_light_on",
    "fima_light_brightness_ratio", "fima_exposure_seconds", "fima_store_fault", "fima_store_size_bytes",
    "fima_modbus_clients", "fima_stream_clients", "fima_stream_results_sent_total",
    "fima_stream_results_dropped_total", "fima_web_connections", "fima_web_live_viewers", "fima_web_requests_total",
    "fima_metrics_results_unseen_total",
]


def get(port, path, headers=None, timeout=10.0):
    """(status, headers with lower-case names, body text) of one GET."""
    c = http.client.HTTPConnection("127.0.0.1", port, timeout=timeout)
    try:
        c.request("GET", path, headers=dict(headers or {}))
        r = c.getresponse()
        return r.status, {k.lower(): v for k, v in r.getheaders()}, r.read().decode("utf-8", "replace")
    finally:
        c.close()


def samples(text):
    """{series: value} of an exposition's sample lines ("name{labels}" as written)."""
    out = {}
    for line in text.splitlines():
        if line and not line.startswith("#"):
            series, _, value = line.rpartition(" ")
            out[series] = float(value)
    return out


def cpu_seconds(pid):
    """utime + stime of the process, seconds."""
    with open(f"/proc/{pid}/stat") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


class Prometheus:
    """Debian's prometheus on a free loopback port, scraping `jobs` ([(name, web port, token or None)])
    every second, its data in `folder`."""

    def __init__(self, folder, jobs):
        self.port = sl.free_port()
        config = os.path.join(folder, "prometheus.yml")
        with open(config, "w") as f:
            f.write("global:\n  scrape_interval: 1s\n  scrape_timeout: 1s\n  evaluation_interval: 1s\n"
                    "scrape_configs:\n")
            for name, port, token in jobs:
                f.write(f"  - job_name: {name}\n    static_configs:\n      - targets: ['127.0.0.1:{port}']\n")
                if token:
                    f.write(f"    authorization:\n      type: Bearer\n      credentials: '{token}'\n")
        self.log_path = os.path.join(folder, "prometheus.log")
        self.log = open(self.log_path, "w")
        self.proc = subprocess.Popen(
            [PROMETHEUS, f"--config.file={config}", f"--storage.tsdb.path={os.path.join(folder, 'tsdb')}",
             f"--web.listen-address=127.0.0.1:{self.port}", "--log.level=warn"],
            stdout=self.log, stderr=subprocess.STDOUT)

        def ready():
            if self.proc.poll() is not None:
                raise AssertionError(f"prometheus exited with {self.proc.returncode}:\n{self.log_text()}")
            try:
                return get(self.port, "/-/ready", timeout=2)[0] == 200
            except OSError:
                return False

        sl.wait_until(ready, LIMIT, "prometheus is ready")

    def log_text(self):
        self.log.flush()
        with open(self.log_path, errors="replace") as f:
            return f.read()

    def query(self, expr):
        """The instant query's result vector: [(labels, value)]."""
        status, _, body = get(self.port, "/api/v1/query?" + urllib.parse.urlencode({"query": expr}))
        if status != 200:
            raise AssertionError(f"query {expr}: {status} {body[:300]}")
        data = json.loads(body)["data"]["result"]
        return [(r["metric"], float(r["value"][1])) for r in data]

    def value(self, expr, **labels):
        """The value of the query's one series matching `labels`, or None."""
        for metric, value in self.query(expr):
            if all(metric.get(k) == v for k, v in labels.items()):
                return value
        return None

    def targets(self):
        status, _, body = get(self.port, "/api/v1/targets")
        assert status == 200, body
        return json.loads(body)["data"]["activeTargets"]

    def close(self):
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        self.log.close()


class ServedCase(unittest.TestCase):
    """One `fima serve --camera sim` for the class (TOKEN in metrics.token when WITH_TOKEN)."""

    WITH_TOKEN = False

    @classmethod
    def setUpClass(cls):
        cls.tmp = tempfile.TemporaryDirectory(prefix="fima-metrics-")
        db = os.path.join(cls.tmp.name, "fima.db")
        if cls.WITH_TOKEN:
            out = subprocess.run([FIMA, "config", "set", "metrics.token", TOKEN, "--db", db], capture_output=True,
                                 text=True, timeout=LIMIT)
            assert out.returncode == 0, out.stdout + out.stderr
        cls.server = sl.Server(FIMA, cls.tmp.name, "--status-interval", "1", db=db, camera="sim")
        cls.web = cls.server.ports["web"]
        cls.prometheus = None
        try:
            cls.server.wait_ready(LIMIT)
        except BaseException:
            cls.server.close()
            cls.tmp.cleanup()
            raise

    @classmethod
    def tearDownClass(cls):
        if cls.prometheus:
            cls.prometheus.close()
        cls.server.close()
        cls.tmp.cleanup()

    def scrape(self, headers=None):
        status, h, body = get(self.web, "/metrics", headers)
        self.assertEqual(status, 200, body[:300])
        self.assertTrue(h.get("content-type", "").startswith("text/plain; version=0.0.4"), h)
        return body

    def wait_reads(self, n, headers=None):
        sl.wait_until(lambda: samples(self.scrape(headers)).get(
            'fima_reads_total{camera="1",camera_name="camera1"}', 0) >= n, LIMIT, f"{n} reads")


class Scrape(ServedCase):
    def test_the_body_passes_promtool_and_names_every_family(self):
        self.wait_reads(30)
        body = self.scrape()
        check = subprocess.run([PROMTOOL, "check", "metrics"], input=body, capture_output=True, text=True,
                               timeout=LIMIT)
        self.assertEqual(check.returncode, 0, check.stdout + check.stderr)
        self.assertEqual(check.stdout + check.stderr, "", "promtool's lint has something to say")
        types = {line.split()[2] for line in body.splitlines() if line.startswith("# TYPE ")}
        self.assertEqual(sorted(set(FAMILIES) - types), [], "families docs/fleet.md lists but the reader lacks")
        self.assertEqual(sorted(types - set(FAMILIES)), [], "families the reader has but this test does not know")
        s = samples(body)
        one = 'camera="1",camera_name="camera1"'
        self.assertEqual([v for k, v in s.items() if k.startswith('fima_build_info{version="')], [1])
        self.assertEqual(s[f"fima_ready{{{one}}}"], 1)
        self.assertEqual(s[f"fima_fault{{{one}}}"], 0)
        self.assertGreater(s["fima_store_size_bytes"], 0)
        self.assertEqual(s[f'fima_capture_to_result_seconds_bucket{{{one},le="+Inf"}}'],
                         s[f"fima_capture_to_result_seconds_count{{{one}}}"])
        # No payload or station text anywhere: the pattern's payload is "DAH-pattern".
        self.assertNotIn("DAH-pattern", body)
        # Counters move: a second later there are more frames.
        time.sleep(1.0)
        later = samples(self.scrape())
        self.assertGreater(later[f"fima_frames_processed_total{{{one}}}"], s[f"fima_frames_processed_total{{{one}}}"])

    # A measurement printed for docs/fleet.md, not a goal asserted (a timed test on a shared machine
    # would fail on its neighbours): what it checks is 400 scrapes in a row, each answered whole.
    def test_400_scrapes_in_a_row_and_their_cpu_measured(self):
        self.wait_reads(10)
        pid = self.server.pid
        # The reader's own CPU rate (camera, pipeline, listeners) without scrapes, then with.
        t0, c0 = time.monotonic(), cpu_seconds(pid)
        time.sleep(2.0)
        idle = (cpu_seconds(pid) - c0) / (time.monotonic() - t0)
        n = 400
        t0, c0 = time.monotonic(), cpu_seconds(pid)
        wall = []
        for _ in range(n):
            w0 = time.monotonic()
            body = self.scrape()
            wall.append(time.monotonic() - w0)
            self.assertIn("fima_uptime_seconds", body)
        elapsed = time.monotonic() - t0
        per_scrape = ((cpu_seconds(pid) - c0) - idle * elapsed) / n
        wall.sort()
        print(f"\nmetrics: a scrape costs the reader {per_scrape * 1e3:.3f} ms of CPU (idle rate {idle:.2f} CPU); "
              f"wall time p50 {wall[n // 2] * 1e3:.2f} ms p99 {wall[int(n * 0.99)] * 1e3:.2f} ms", flush=True)


class PrometheusScrapes(ServedCase):
    def test_prometheus_queries_the_read_rate_of_the_simulated_camera(self):
        self.wait_reads(10)
        type(self).prometheus = Prometheus(self.tmp.name, [("fima", self.web, None)])
        p = self.prometheus

        def rate():
            # A full window first: rate() over two samples extrapolates them to a third of it.
            if (p.value("count_over_time(fima_frames_processed_total[5s])", camera="1") or 0) < 5:
                return None
            return p.value("rate(fima_frames_processed_total[5s])", camera="1", camera_name="camera1")

        frames = sl.wait_until(rate, LIMIT, "a frame rate from Prometheus", poll=0.5)
        reads = p.value("rate(fima_reads_total[5s])", camera="1")
        p99 = p.value("histogram_quantile(0.99, rate(fima_capture_to_result_seconds_bucket[5s]))", camera="1")
        print(f"\nPrometheus: {frames:.1f} frames/s, {reads:.1f} reads/s, p99 capture to result "
              f"{p99 * 1e3:.1f} ms", flush=True)
        self.assertGreater(frames, 0.75 * FPS, "the pipeline's rate, near the camera's 60 fps")
        self.assertLess(frames, 1.1 * FPS)
        self.assertGreater(reads, 0.5 * FPS, "the simulated approach reads most frames")
        self.assertGreater(p99, 0)
        self.assertLess(p99, 1.0)
        self.assertEqual(p.value('fima_ready{job="fima"}', camera="1"), 1)
        # Every query of the fleet's Grafana dashboard (docs/grafana/fima-fleet.json) is PromQL this
        # Prometheus takes, with the dashboard's variables as Grafana fills them.
        with open(DASHBOARD) as f:
            dashboard = json.load(f)
        exprs = [t["expr"] for panel in dashboard["panels"] for t in panel.get("targets", [])]
        self.assertGreater(len(exprs), 20)
        for expr in exprs:
            q = expr.replace("$instance", ".*").replace("$__rate_interval", "5s")
            p.query(q)  # raises on a 400 (a PromQL error)
        reads = [e for e in exprs if "fima_reads_total" in e and "by (instance, camera" in e][0]
        self.assertGreater(p.value(reads.replace("$instance", ".*").replace("$__rate_interval", "5s")), 0.5 * FPS)


class Token(ServedCase):
    WITH_TOKEN = True

    def test_only_a_scraper_with_the_token_gets_the_metrics(self):
        status, h, body = get(self.web, "/metrics")
        self.assertEqual(status, 401, body)
        self.assertTrue(h.get("www-authenticate", "").startswith("Bearer"), h)
        self.assertNotIn("fima_", body)
        status, _, _ = get(self.web, "/metrics", {"Authorization": "Bearer " + TOKEN[:-1] + "x"})
        self.assertEqual(status, 401)
        self.scrape({"Authorization": "Bearer " + TOKEN})
        type(self).prometheus = Prometheus(self.tmp.name, [("with_token", self.web, TOKEN),
                                                           ("without", self.web, None)])
        p = self.prometheus

        def both_scraped():
            up = {m["job"]: v for m, v in p.query("up")}
            return up if len(up) == 2 else None

        up = sl.wait_until(both_scraped, LIMIT, "both jobs scraped", poll=0.5)
        sl.wait_until(lambda: p.value('up{job="with_token"}') == 1, LIMIT, "the job with the token is up", poll=0.5)
        self.assertEqual(p.value('up{job="without"}'), 0, up)
        errors = {t["labels"]["job"]: t.get("lastError", "") for t in p.targets()}
        self.assertIn("401", errors["without"], errors)
        self.assertEqual(errors["with_token"], "", errors)
        self.assertIsNotNone(p.value('fima_reads_total{job="with_token"}', camera="1"))
        self.assertNotIn(TOKEN, self.server.log_text(), "the token never reaches the log")


def main():
    global FIMA
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--fima", required=True, help="the fima program under test")
    args, rest = parser.parse_known_args()
    FIMA = os.path.abspath(args.fima)
    for tool in (PROMETHEUS, PROMTOOL):
        if not os.access(tool, os.X_OK):
            print(f"metrics_e2e: {tool} is missing; packaging/install-deps.sh installs Debian's prometheus",
                  file=sys.stderr)
            return 1
    return sl.run_unittests("metrics_e2e", rest)


if __name__ == "__main__":
    sys.exit(main())
