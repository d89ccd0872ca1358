// The web UI as `fima serve` runs it: access control, the live view, the REST API and the HTTP
// server, wired to the service's store and result bus (docs/http-api.md). Kept apart from
// ReaderService so that the service only says what to start and when to stop it.
// Threads: the HTTP server's sessions on the service's io_context, its worker pool for handlers,
// the live view's encoder thread, the no-read buffer's (from construction). stop() ends them in
// that order.
// Thread-safety: thread-bound to the service's thread (start/stop); its hooks are thread-safe.
#pragma once

#include <functional>
#include <memory>
#include <string>
#include <vector>

#include <boost/asio/io_context.hpp>
#include <nlohmann/json.hpp>

#include "core/common/expected.hpp"
#include "server/pipeline/no_read_buffer.hpp"
#include "server/pipeline/result_bus.hpp"
#include "server/store/store.hpp"
#include "web/authenticator.hpp"
#include "web/http_server.hpp"
#include "web/live_view.hpp"
#include "web/router.hpp"
#include "web/tls_certificate.hpp"
#include "web/web_api.hpp"

namespace fima::app {

struct WebUiOptions {
    std::string bind = "127.0.0.1";
    int port = 8080;    // 0: any free port
    std::string stream; // camera 1's pipeline stream (its name)
    // Every camera's name, camera 1 first (docs/server.md "Several cameras"); camera k's results
    // are those with FrameResult::camera_number k, its stream cameras[k - 1].
    std::vector<std::string> cameras;
    // The hooks of web::WebBackend (web/api/api_context.hpp), each thread-safe: the status; the
    // settings stored for camera k (1..N) to apply live; camera k's new format (camera, width,
    // height, fps); camera k's active calibration changed (0: every camera's); the log.
    std::function<nlohmann::json()> status;
    std::function<void(int camera, const server::SettingMap&)> apply_settings;
    std::function<Expected<std::string>(int camera, int, int, double)> change_camera_format;
    std::function<void(int camera)> calibration_changed;
    std::function<void(server::EventLevel, const std::string&, const std::string&)> log_event;
    std::function<Expected<web::ReaderMetrics>()> metrics; // GET /metrics' values (web/reader_metrics.hpp)
    // The settings this run uses, its restart, the read-rate watch (web/running_settings.hpp).
    web::ServiceSettingsHooks service_settings;
    // HTTPS on the web port (docs/security.md "HTTPS"): `tls` the plant's certificate and key
    // (web.tls_certificate, web.tls_key), both empty for the self-signed pair at `tls_self_signed`
    // (made at the first start with HTTPS). When they cannot be used, the web port is not opened
    // (an error in the log, problem() says why) and the rest of the reader serves on.
    bool https = false;
    web::TlsFiles tls;
    web::TlsFiles tls_self_signed;
    // Where the first start's one-time setup code is written (mode 0600; removed once the admin
    // is set up), besides the log. Empty: the log alone.
    std::string setup_code_file;
    // Where the no-read images are also written (fima serve --record-dir's no-reads/ folder;
    // server/pipeline/no_read_buffer.hpp). Empty: they are kept in memory only.
    std::string no_read_dir;
};

class WebUi {
  public:
    WebUi(boost::asio::io_context& io, server::Store& store, server::ResultBus& bus, WebUiOptions options);
    ~WebUi();
    WebUi(const WebUi&) = delete;
    WebUi& operator=(const WebUi&) = delete;
    WebUi(WebUi&&) = delete;
    WebUi& operator=(WebUi&&) = delete;

    // Listens. Errors: an address that is not an IP address, a port in use. HTTPS's certificate or
    // key unusable is none: the web port stays closed (port() 0) and problem() says why.
    [[nodiscard]] Status start();
    void stop();
    [[nodiscard]] int port() const;
    [[nodiscard]] web::HttpServerStats stats() const;
    [[nodiscard]] bool https() const { return options_.https; }
    [[nodiscard]] const std::string& problem() const { return problem_; } // why the web port is closed

  private:
    // HTTPS's server context: the plant's pair or the self-signed one (made when missing), each
    // checked; its fingerprint and any warning (expired, not yet valid) in the log.
    Expected<std::shared_ptr<boost::asio::ssl::context>> tlsContext(const std::vector<std::string>& host_names);
    // Before the first account exists: the setup code in the log and its file.
    void announceSetupCode();

    boost::asio::io_context& io_;
    server::Store& store_;
    WebUiOptions options_;
    web::Authenticator auth_;
    web::LiveView live_;
    server::NoReadBuffer no_reads_; // before api_, which serves it
    std::unique_ptr<web::WebApi> api_;
    web::Router router_;
    std::unique_ptr<web::HttpServer> server_;
    std::string problem_;
};

} // namespace fima::app
