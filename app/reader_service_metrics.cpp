// ReaderService's part of GET /metrics (docs/fleet.md "Prometheus"): the values the service
// already has, gathered for web/reader_metrics.hpp. What /api/status shows (health, faults, the
// light, clients, the store's state, the MQTT publisher's) is read from webStatus() itself, so the
// two never disagree; the counts come from the pipeline (every result, 64 bits) and the listeners.
#include <chrono>
#include <filesystem>

#include "app/reader_service.hpp"
#include "app/version.hpp"
#include "app/web_ui.hpp"

namespace fima::app {

Expected<web::ReaderMetrics> ReaderService::metrics() const {
    web::ReaderMetrics m;
    m.version = kVersion;
    const auto steady_now = std::chrono::steady_clock::now();
    const auto wall_start = std::chrono::system_clock::now() - (steady_now - started_);
    m.start_time_s = std::chrono::duration<double>(wall_start.time_since_epoch()).count();
    for (const auto& c : cameras_) {
        web::CameraMetrics& cm = m.cameras.emplace_back();
        cm.number = c->number;
        cm.name = c->name;
        if (pipeline_) cm.stream = pipeline_->stats(c->stream);
        cm.skipped_frames = c->capture ? c->capture->skippedFrames() : 0;
        cm.results = c->result_metrics.snapshot();
    }
    if (auto s = web::applyStatus(m, webStatus()); !s) return s.error();
    std::error_code ec;
    const auto db = std::filesystem::file_size(options_.db, ec);
    if (!ec) {
        std::error_code wal_ec;
        const auto wal = std::filesystem::file_size(options_.db + "-wal", wal_ec);
        m.store_bytes = db + (wal_ec ? 0 : wal);
    }
    if (stream_server_) {
        const auto ss = stream_server_->stats();
        m.stream_results_sent = ss.results_sent;
        m.stream_results_dropped = ss.results_dropped;
    }
    if (web_) {
        const auto ws = web_->stats();
        m.web_connections = ws.active;
        m.web_viewers = ws.viewers;
        m.web_requests = ws.requests;
    }
    if (modbus_feed_) m.results_unseen = modbus_feed_->dropped();
    return m;
}

} // namespace fima::app
