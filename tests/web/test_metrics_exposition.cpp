// The Prometheus text exposition writer (web/metrics_exposition.hpp) and the reader's metrics on
// it (web/reader_metrics.hpp): the format's lines, escaping, histograms, every naming rule refused
// with its reason, the reader's families from a status like /api/status's, and a render's cost.
#include <gtest/gtest.h>

#include <chrono>
#include <cstdio>
#include <fstream>
#include <limits>
#include <sstream>
#include <string>

#include <nlohmann/json.hpp>

#include "tests/support/temp_dir.hpp"
#include "web/metrics_exposition.hpp"
#include "web/reader_metrics.hpp"

namespace web = fima::web;
using nlohmann::json;
using web::MetricType;

namespace {

std::string render(const std::function<void(web::MetricsWriter&)>& f) {
    web::MetricsWriter w;
    f(w);
    auto out = w.finish();
    EXPECT_TRUE(out.ok()) << (out ? "" : out.error().message);
    return out ? *out : std::string();
}

std::string refusal(const std::function<void(web::MetricsWriter&)>& f) {
    web::MetricsWriter w;
    f(w);
    auto out = w.finish();
    return out ? std::string("(accepted)") : out.error().message;
}

// A status object as ReaderService::webStatus() makes it, for camera 1 (and 2).
json statusOf(int cameras) {
    json list = json::array();
    for (int k = 1; k <= cameras; ++k) {
        list.push_back({{"number", k},
                        {"name", "camera" + std::to_string(k)},
                        {"camera_state", k == 2 ? "lost" : "reading"},
                        {"ready", k == 1},
                        {"fault", k == 2},
                        {"image_degraded", false},
                        {"calibration_mismatch", k == 2},
                        {"light_on", true},
                        {"exposure_us", 2000.0},
                        {"light", {{"driver", "sim"}, {"ok", true}, {"problem", nullptr}, {"brightness", 0.8}}}});
    }
    return {{"cameras", list},     {"uptime_s", 12},      {"store", {{"ok", true}, {"state", "ok"}}},
            {"modbus_clients", 2}, {"stream_clients", 1}, {"mqtt", {{"state", "off"}}}};
}

web::ReaderMetrics sampleMetrics(int cameras) {
    web::ReaderMetrics m;
    m.version = "1.2.3";
    m.start_time_s = 1.7e9;
    for (int k = 1; k <= cameras; ++k) {
        web::CameraMetrics& c = m.cameras.emplace_back();
        c.number = k;
        c.name = "camera" + std::to_string(k);
        c.stream.emitted = 1000;
        c.stream.reads = 900;
        c.stream.valid_poses = 850;
        c.stream.no_reads = 100;
        c.stream.dropped = 3;
        c.skipped_frames = 2;
        web::ResultMetrics r;
        c.results = r.snapshot();
    }
    EXPECT_TRUE(web::applyStatus(m, statusOf(cameras)).ok());
    m.store_bytes = 4096;
    return m;
}

} // namespace

TEST(MetricsExposition, CountersAndGaugesWithHelpTypeAndLabels) {
    const std::string text = render([](web::MetricsWriter& w) {
        w.family("fima_reads_total", MetricType::Counter, "Frames read.");
        w.sample({{"camera", "1"}, {"camera_name", "front"}}, std::uint64_t{42});
        w.sample({{"camera", "2"}, {"camera_name", "rear"}}, std::uint64_t{18446744073709551615ULL});
        w.family("fima_up", MetricType::Gauge, "Up.");
        w.sample({}, 1.0);
    });
    EXPECT_EQ(text, "# HELP fima_reads_total Frames read.\n"
                    "# TYPE fima_reads_total counter\n"
                    "fima_reads_total{camera=\"1\",camera_name=\"front\"} 42\n"
                    "fima_reads_total{camera=\"2\",camera_name=\"rear\"} 18446744073709551615\n"
                    "# HELP fima_up Up.\n"
                    "# TYPE fima_up gauge\n"
                    "fima_up 1\n");
}

TEST(MetricsExposition, LabelValuesAndHelpAreEscaped) {
    const std::string text = render([](web::MetricsWriter& w) {
        w.family("fima_x", MetricType::Gauge, "a \\ back\nslash");
        w.sample({{"name", "a\"b\\c\nd"}}, 0.5);
    });
    EXPECT_NE(text.find("# HELP fima_x a \\\\ back\\nslash\n"), std::string::npos) << text;
    EXPECT_NE(text.find("fima_x{name=\"a\\\"b\\\\c\\nd\"} 0.5\n"), std::string::npos) << text;
}

TEST(MetricsExposition, ValuesReadBackAsGoParsesThem) {
    EXPECT_EQ(web::formatMetricValue(0.001), "0.001");
    EXPECT_EQ(web::formatMetricValue(1.0), "1");
    EXPECT_EQ(web::formatMetricValue(-2.5), "-2.5");
    EXPECT_EQ(web::formatMetricValue(1e-7), "1e-07");
    EXPECT_EQ(web::formatMetricValue(std::numeric_limits<double>::infinity()), "+Inf");
    EXPECT_EQ(web::formatMetricValue(-std::numeric_limits<double>::infinity()), "-Inf");
    EXPECT_EQ(web::formatMetricValue(std::numeric_limits<double>::quiet_NaN()), "NaN");
    EXPECT_EQ(std::stod(web::formatMetricValue(0.1 + 0.2)), 0.1 + 0.2); // round trip
}

TEST(MetricsExposition, HistogramBucketsAreCumulativeUpToInf) {
    web::Histogram h({0.01, 0.1, 1.0});
    for (const double v : {0.005, 0.01, 0.05, 0.5, 2.0, 3.0})
        h.observe(v);
    h.observe(std::numeric_limits<double>::quiet_NaN()); // ignored
    const std::string text = render([&](web::MetricsWriter& w) {
        w.family("fima_latency_seconds", MetricType::Histogram, "Latency.");
        w.histogram({{"camera", "1"}}, h.snapshot());
    });
    EXPECT_EQ(text, std::string("# HELP fima_latency_seconds Latency.\n"
                                "# TYPE fima_latency_seconds histogram\n"
                                "fima_latency_seconds_bucket{camera=\"1\",le=\"0.01\"} 2\n"
                                "fima_latency_seconds_bucket{camera=\"1\",le=\"0.1\"} 3\n"
                                "fima_latency_seconds_bucket{camera=\"1\",le=\"1\"} 4\n"
                                "fima_latency_seconds_bucket{camera=\"1\",le=\"+Inf\"} 6\n"
                                "fima_latency_seconds_sum{camera=\"1\"} ") +
                        web::formatMetricValue(0.005 + 0.01 + 0.05 + 0.5 + 2.0 + 3.0) +
                        "\n"
                        "fima_latency_seconds_count{camera=\"1\"} 6\n");
    EXPECT_EQ(h.snapshot().count(), 6U);
}

TEST(MetricsExposition, AHistogramWithoutLabelsAndWithoutObservations) {
    web::Histogram h({0.5});
    const std::string text = render([&](web::MetricsWriter& w) {
        w.family("h_seconds", MetricType::Histogram, "h");
        w.histogram({}, h.snapshot());
    });
    EXPECT_NE(text.find("h_seconds_bucket{le=\"0.5\"} 0\nh_seconds_bucket{le=\"+Inf\"} 0\nh_seconds_sum 0\n"
                        "h_seconds_count 0\n"),
              std::string::npos)
        << text;
}

TEST(MetricsExposition, EveryNamingRuleIsRefusedWithItsReason) {
    using W = web::MetricsWriter;
    EXPECT_EQ(refusal([](W& w) { w.family("fima_reads", MetricType::Counter, ""); }),
              "metric 'fima_reads' is a counter: its name must end in _total");
    EXPECT_EQ(refusal([](W& w) { w.family("fima_up_total", MetricType::Gauge, ""); }),
              "metric 'fima_up_total' ends in _total but is not a counter");
    EXPECT_EQ(refusal([](W& w) { w.family("fima_x_bucket", MetricType::Histogram, ""); }),
              "metric 'fima_x_bucket' ends in _bucket, a histogram's series suffix");
    EXPECT_EQ(refusal([](W& w) { w.family("1fima", MetricType::Gauge, ""); }),
              "metric '1fima' is not a valid metric name ([a-zA-Z_:][a-zA-Z0-9_:]*)");
    EXPECT_EQ(refusal([](W& w) { w.family("fima-x", MetricType::Gauge, ""); }),
              "metric 'fima-x' is not a valid metric name ([a-zA-Z_:][a-zA-Z0-9_:]*)");
    EXPECT_EQ(refusal([](W& w) {
                  w.family("fima_x", MetricType::Gauge, "");
                  w.family("fima_x", MetricType::Gauge, "");
              }),
              "metric family 'fima_x' written twice");
    EXPECT_EQ(refusal([](W& w) { w.sample({}, 1.0); }), "a sample before any metric family");
    EXPECT_EQ(refusal([](W& w) {
                  w.family("fima_x", MetricType::Gauge, "");
                  w.sample({{"a", "1"}, {"b", "2"}}, 1.0);
                  w.sample({{"b", "2"}, {"a", "1"}}, 2.0); // the same series, labels in another order
              }),
              "metric 'fima_x': two samples with the same labels");
    EXPECT_EQ(refusal([](W& w) {
                  w.family("fima_x", MetricType::Gauge, "");
                  w.sample({{"__name", "1"}}, 1.0);
              }),
              "metric 'fima_x': label name '__name' is not valid ([a-zA-Z_][a-zA-Z0-9_]*, no __ prefix)");
    EXPECT_EQ(refusal([](W& w) {
                  w.family("fima_x", MetricType::Gauge, "");
                  w.sample({{"a", "1"}, {"a", "2"}}, 1.0);
              }),
              "metric 'fima_x': label 'a' given twice");
    EXPECT_EQ(refusal([](W& w) {
                  w.family("fima_x", MetricType::Gauge, "");
                  w.sample({{"a", std::string(300, 'x')}}, 1.0);
              }),
              "metric 'fima_x': label 'a' longer than 256 bytes");
    EXPECT_EQ(refusal([](W& w) {
                  w.family("fima_x_seconds", MetricType::Histogram, "");
                  w.histogram({{"le", "1"}}, web::Histogram({1.0}).snapshot());
              }),
              "metric 'fima_x_seconds': a histogram's labels cannot include le");
    EXPECT_EQ(refusal([](W& w) {
                  w.family("fima_x_total", MetricType::Counter, "");
                  w.sample({}, -1.0);
              }),
              "metric 'fima_x_total': a counter of -1");
    EXPECT_EQ(refusal([](W& w) {
                  w.family("fima_x_total", MetricType::Counter, "");
                  w.histogram({}, web::Histogram({1.0}).snapshot());
              }),
              "metric 'fima_x_total': a histogram's samples in a counter");
    EXPECT_EQ(refusal([](W& w) {
                  w.family("fima_x_seconds", MetricType::Histogram, "");
                  w.sample({}, 1.0);
              }),
              "metric 'fima_x_seconds': a single sample in a histogram");
    EXPECT_EQ(refusal([](W& w) {
                  w.family("fima_x_seconds", MetricType::Histogram, "");
                  web::HistogramSnapshot bad;
                  bad.bounds = {2.0, 1.0};
                  bad.counts = {0, 0, 0};
                  w.histogram({}, bad);
              }),
              "metric 'fima_x_seconds': bucket bounds must be finite and strictly increasing");
    EXPECT_EQ(refusal([](W& w) {
                  w.family("fima_x_seconds", MetricType::Histogram, "");
                  web::HistogramSnapshot bad;
                  bad.bounds = {1.0};
                  w.histogram({}, bad);
              }),
              "metric 'fima_x_seconds': 0 bucket counts for 1 bounds (one more expected: +Inf)");
    EXPECT_EQ(refusal([](W& w) {
                  w.family("fima_x", MetricType::Gauge, "");
                  for (int i = 0; i <= 1000; ++i)
                      w.sample({{"i", std::to_string(i)}}, 1.0);
              }),
              "metric 'fima_x': more than 1000 series (labels of unbounded cardinality?)");
}

TEST(MetricsExposition, NamesAndLabelNames) {
    EXPECT_TRUE(web::isValidMetricName("fima_reads_total"));
    EXPECT_TRUE(web::isValidMetricName("job:fima_reads:rate5m"));
    EXPECT_FALSE(web::isValidMetricName(""));
    EXPECT_FALSE(web::isValidMetricName("fima reads"));
    EXPECT_FALSE(web::isValidMetricName("fimä"));
    EXPECT_TRUE(web::isValidLabelName("camera_name"));
    EXPECT_FALSE(web::isValidLabelName("camera:name"));
    EXPECT_FALSE(web::isValidLabelName("9camera"));
    EXPECT_FALSE(web::isValidLabelName("__camera"));
}

// The reader's families from the values a status gives: each per camera with its two labels,
// the failures by reason, the MQTT state only where a publisher runs.
TEST(ReaderMetrics, EveryFamilyFromTheStatusAndThePipeline) {
    web::ReaderMetrics m = sampleMetrics(2);
    auto text = web::renderReaderMetrics(m);
    ASSERT_TRUE(text.ok()) << text.error().message;
    for (const char* line :
         {"fima_build_info{version=\"1.2.3\"} 1\n",
          "fima_reads_total{camera=\"1\",camera_name=\"camera1\"} 900\n",
          "fima_frames_processed_total{camera=\"2\",camera_name=\"camera2\"} 1000\n",
          "fima_valid_poses_total{camera=\"1\",camera_name=\"camera1\"} 850\n",
          "fima_no_reads_total{camera=\"1\",camera_name=\"camera1\"} 100\n",
          "fima_read_failures_total{camera=\"1\",camera_name=\"camera1\",reason=\"no_marker\"} 0\n",
          "fima_read_failures_total{camera=\"2\",camera_name=\"camera2\",reason=\"pose_not_valid\"} 0\n",
          "fima_frames_dropped_total{camera=\"1\",camera_name=\"camera1\"} 3\n",
          "fima_frames_skipped_total{camera=\"1\",camera_name=\"camera1\"} 2\n",
          "fima_capture_to_result_seconds_bucket{camera=\"1\",camera_name=\"camera1\",le=\"0.0167\"} 0\n",
          "fima_detection_seconds_count{camera=\"2\",camera_name=\"camera2\"} 0\n",
          "fima_ready{camera=\"1\",camera_name=\"camera1\"} 1\n",
          "fima_fault{camera=\"2\",camera_name=\"camera2\"} 1\n",
          "fima_camera_fault{camera=\"2\",camera_name=\"camera2\"} 1\n",
          "fima_calibration_mismatch{camera=\"2\",camera_name=\"camera2\"} 1\n",
          "fima_light_brightness_ratio{camera=\"1\",camera_name=\"camera1\"} 0.8\n",
          "fima_exposure_seconds{camera=\"1\",camera_name=\"camera1\"} 0.002\n",
          "fima_store_fault 0\n",
          "fima_store_size_bytes 4096\n",
          "fima_modbus_clients 2\n",
          "fima_stream_clients 1\n",
          "fima_uptime_seconds 12\n"}) {
        EXPECT_NE(text->find(line), std::string::npos) << line;
    }
    EXPECT_EQ(text->find("fima_mqtt"), std::string::npos) << "MQTT off: no MQTT metrics";
}

TEST(ReaderMetrics, TheMqttPublishersStateWhenItRuns) {
    web::ReaderMetrics m = sampleMetrics(1);
    json status = statusOf(1);
    status["mqtt"] = {{"state", "connected"},
                      {"messages_sent", 120},
                      {"dropped", {{"queue_full", 3}, {"disconnected", 4}, {"failed", 0}}},
                      {"reconnects", 2},
                      {"last_error", nullptr}};
    ASSERT_TRUE(web::applyStatus(m, status).ok());
    auto text = web::renderReaderMetrics(m);
    ASSERT_TRUE(text.ok()) << text.error().message;
    for (const char* line :
         {"fima_mqtt_connected 1\n", "fima_mqtt_messages_sent_total 120\n",
          "fima_mqtt_messages_dropped_total{reason=\"queue_full\"} 3\n",
          "fima_mqtt_messages_dropped_total{reason=\"disconnected\"} 4\n", "fima_mqtt_reconnects_total 2\n"})
        EXPECT_NE(text->find(line), std::string::npos) << line;
    status["mqtt"]["state"] = "connecting";
    ASSERT_TRUE(web::applyStatus(m, status).ok());
    EXPECT_NE(web::renderReaderMetrics(m)->find("fima_mqtt_connected 0\n"), std::string::npos);
}

TEST(ReaderMetrics, AStatusWithoutAFieldIsAnErrorNamingIt) {
    web::ReaderMetrics m = sampleMetrics(1);
    json status = statusOf(1);
    status["cameras"][0].erase("fault");
    auto s = web::applyStatus(m, status);
    ASSERT_FALSE(s.ok());
    EXPECT_EQ(s.error().message, "status of camera 1 has no boolean 'fault'");
    status = statusOf(1);
    status["cameras"][0]["number"] = 3;
    EXPECT_EQ(web::applyStatus(m, status).error().message, "the status has no camera 1");
    status = statusOf(1);
    status["mqtt"] = {{"state", 7}}; // not a word: no MQTT metrics, no exception
    EXPECT_TRUE(web::applyStatus(m, status).ok());
    EXPECT_FALSE(m.mqtt.has_value());
}

// Results counted by the no-read page's reasons, their times in seconds into the buckets.
TEST(ReaderMetrics, ResultsByReasonAndTheirTimes) {
    web::ResultMetrics rm;
    fima::server::FrameResult r;
    r.frame.capture_time = fima::server::SteadyClock::now();
    r.detect_start = r.frame.capture_time + std::chrono::milliseconds(2);
    r.detect_end = r.detect_start + std::chrono::milliseconds(8);
    r.emitted = r.frame.capture_time + std::chrono::milliseconds(12);
    r.state = fima::server::FrameState::NoRead; // nothing marker-like
    rm.observe(r);
    r.detection.candidates_aruco = 2; // markers seen, no pattern
    rm.observe(r);
    r.state = fima::server::FrameState::Read; // read without intrinsics: no failure
    rm.observe(r);
    r.camera = fima::pose::CameraIntrinsics{};
    rm.observe(r); // read with intrinsics, pose not valid
    r.state = fima::server::FrameState::ValidPose;
    rm.observe(r);
    const auto s = rm.snapshot();
    EXPECT_EQ(s.failures[0], 1U); // no_marker
    EXPECT_EQ(s.failures[1], 1U); // no_pattern
    EXPECT_EQ(s.failures[2], 1U); // pose_not_valid
    EXPECT_EQ(s.observed, 5U);
    EXPECT_EQ(s.latency.count(), 5U);
    EXPECT_NEAR(s.latency.sum, 5 * 0.012, 1e-9);
    EXPECT_NEAR(s.detection.sum, 5 * 0.008, 1e-9);
    EXPECT_EQ(s.latency.counts[4], 5U); // 12 ms: in (0.01, 0.0167]
}

// What a scrape costs to render: four cameras, every family (docs/fleet.md quotes the figure).
// Four cameras stay a small page: the series are bounded by the cameras and the fixed reasons, not
// by anything read (no payload in a label). Its cost is measured, not asserted here: the e2e
// suite prints a scrape's CPU (e2e.Metrics.Scrape; docs/fleet.md "Prometheus").
TEST(ReaderMetrics, FourCamerasStayASmallPage) {
    web::ReaderMetrics m = sampleMetrics(2);
    m.cameras.push_back(m.cameras[0]);
    m.cameras.back().number = 3;
    m.cameras.push_back(m.cameras[0]);
    m.cameras.back().number = 4;
    const std::string one = *web::renderReaderMetrics(sampleMetrics(1));
    const std::string four = *web::renderReaderMetrics(m);
    const auto series = [](const std::string& text) { // the sample lines (not # HELP, # TYPE)
        std::istringstream in(text);
        std::size_t n = 0;
        for (std::string line; std::getline(in, line);)
            n += !line.empty() && line[0] != '#' ? 1 : 0;
        return n;
    };
    EXPECT_LT(four.size(), 64U * 1024) << "a scrape of four cameras is tens of kB";
    EXPECT_LT(series(four), 4 * series(one)) << "per-camera series grow with the cameras, the reader's do not";
}

// Debian's promtool takes the reader's whole exposition without a lint complaint.
TEST(ReaderMetrics, PromtoolFindsNothingToLint) {
    if (std::ifstream("/usr/bin/promtool").fail()) GTEST_SKIP() << "no /usr/bin/promtool (Debian package prometheus)";
    fima::testing::TempDir dir;
    web::ReaderMetrics m = sampleMetrics(2);
    json status = statusOf(2);
    status["mqtt"] = {
        {"state", "connected"}, {"messages_sent", 1}, {"dropped", {{"queue_full", 0}}}, {"reconnects", 0}};
    ASSERT_TRUE(web::applyStatus(m, status).ok());
    const std::string path = dir.file("metrics.txt");
    std::ofstream(path) << *web::renderReaderMetrics(m);
    const std::string command = "/usr/bin/promtool check metrics < " + path + " 2>&1";
    FILE* p = ::popen(command.c_str(), "r");
    ASSERT_NE(p, nullptr);
    std::string out;
    char buf[512];
    while (std::fgets(buf, sizeof buf, p) != nullptr)
        out += buf;
    EXPECT_EQ(::pclose(p), 0) << out;
    EXPECT_EQ(out, "") << out;
}
