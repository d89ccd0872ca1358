// The web UI as `fima serve` runs it: access control, the live view, the REST API and the HTTP
// server, wired to the service's store and result bus (docs/http-api.md). Kept apart from
// ReaderService so that the service only says what to start and when to stop it.
// Threads: the HTTP server's sessions on the service's io_context, its worker pool for handlers,
// the live view's encoder thread. stop() ends them in that order.
// Thread-safety: thread-bound to the service's thread (start/stop); its hooks are thread-safe.
#pragma once

#include <functional>
#include <memory>
#include <string>

#include <boost/asio/io_context.hpp>
#include <nlohmann/json.hpp>

#include "core/common/expected.hpp"
#include "server/pipeline/result_bus.hpp"
#include "server/store/store.hpp"
#include "web/authenticator.hpp"
#include "web/http_server.hpp"
#include "web/live_view.hpp"
#include "web/router.hpp"
#include "web/web_api.hpp"

namespace fima::app {

struct WebUiOptions {
    std::string bind = "127.0.0.1";
    int port = 8080;                                                             // 0: any free port
    std::string stream;                                                          // the camera's pipeline stream
    std::function<nlohmann::json()> status;                                      // thread-safe
    std::function<void(const server::SettingMap&)> apply_settings;               // thread-safe
    std::function<Expected<std::string>(int, int, double)> change_camera_format; // web::WebBackend's
    std::function<void()> calibration_changed;                                   // thread-safe
    std::function<void(server::EventLevel, const std::string&, const std::string&)> log_event; // thread-safe
    // Where the first start's one-time setup code is written (mode 0600; removed once the admin
    // is set up), besides the log. Empty: the log alone.
    std::string setup_code_file;
};

class WebUi {
  public:
    WebUi(boost::asio::io_context& io, server::Store& store, server::ResultBus& bus, WebUiOptions options);
    ~WebUi();
    WebUi(const WebUi&) = delete;
    WebUi& operator=(const WebUi&) = delete;
    WebUi(WebUi&&) = delete;
    WebUi& operator=(WebUi&&) = delete;

    // Listens. Errors: an address that is not an IP address, a port in use.
    [[nodiscard]] Status start();
    void stop();
    [[nodiscard]] int port() const;
    [[nodiscard]] web::HttpServerStats stats() const;

  private:
    // Before the first account exists: the setup code in the log and its file.
    void announceSetupCode();

    boost::asio::io_context& io_;
    server::Store& store_;
    WebUiOptions options_;
    web::Authenticator auth_;
    web::LiveView live_;
    std::unique_ptr<web::WebApi> api_;
    web::Router router_;
    std::unique_ptr<web::HttpServer> server_;
};

} // namespace fima::app
