#include "app/web_ui.hpp"

#include <fcntl.h>
#include <unistd.h>

#include <algorithm>
#include <array>
#include <chrono>

#include <boost/asio/ip/address.hpp>

#include "app/version.hpp"

namespace fima::app {
namespace {

std::string thisHostName() {
    std::array<char, 256> host{};
    if (gethostname(host.data(), host.size() - 1) != 0) return {};
    return host.data();
}

// The names the Host header may carry: the setting's and this machine's host name.
std::vector<std::string> hostNames(const server::Store& store) {
    std::vector<std::string> names;
    if (auto v = store.setting(server::setting::kWebHostNames)) {
        std::size_t start = 0;
        while (start <= v->size()) {
            const auto end = std::min(v->find(',', start), v->size());
            if (end > start) names.push_back(v->substr(start, end - start));
            start = end + 1;
        }
    }
    if (auto host = thisHostName(); !host.empty()) names.push_back(std::move(host));
    return names;
}

// The no-read buffer's options from the store's recordings.* settings (docs/server.md "No-read images").
server::NoReadOptions noReadOptions(const server::Store& store, const WebUiOptions& o) {
    server::NoReadOptions n;
    n.frames = static_cast<std::size_t>(store.get(server::setting::kRecordingsNoReadFrames));
    n.interval = std::chrono::milliseconds(store.get(server::setting::kRecordingsNoReadIntervalMs));
    n.keep_free_bytes = static_cast<std::uint64_t>(store.get(server::setting::kRecordingsKeepFreeMb)) << 20;
    n.directory = o.no_read_dir;
    n.cameras = o.cameras;
    return n;
}

// Every camera named: one camera, `stream`, when the service lists none.
WebUiOptions withCameras(WebUiOptions o) {
    if (o.cameras.empty()) o.cameras.push_back(o.stream);
    return o;
}

} // namespace

WebUi::WebUi(boost::asio::io_context& io, server::Store& store, server::ResultBus& bus, WebUiOptions options)
    : io_(io), store_(store), options_(withCameras(std::move(options))), auth_(store),
      live_(bus, web::liveViewOptions(store), options_.cameras), no_reads_(noReadOptions(store, options_)),
      router_(auth_) {
    web::WebBackend backend;
    backend.store = &store_;
    backend.bus = &bus;
    backend.stream = options_.stream;
    backend.cameras = options_.cameras;
    backend.live = &live_;
    backend.version = kVersion;
    backend.status = options_.status;
    // The no-read buffer's settings apply live here; the rest go to the service.
    backend.apply_settings = [this, apply = options_.apply_settings](int camera, const server::SettingMap& changed) {
        if (server::holds(changed, server::setting::kRecordingsNoReadFrames) ||
            server::holds(changed, server::setting::kRecordingsNoReadIntervalMs)) {
            no_reads_.setLimits(static_cast<std::size_t>(store_.get(server::setting::kRecordingsNoReadFrames)),
                                std::chrono::milliseconds(store_.get(server::setting::kRecordingsNoReadIntervalMs)));
        }
        if (apply) apply(camera, changed);
    };
    backend.change_camera_format = options_.change_camera_format;
    backend.calibration_changed = options_.calibration_changed;
    backend.log_event = options_.log_event;
    backend.metrics = options_.metrics;
    backend.service_settings = options_.service_settings;
    backend.setup_done = [file = options_.setup_code_file] {
        if (!file.empty()) ::unlink(file.c_str());
    };
    api_ = std::make_unique<web::WebApi>(std::move(backend), auth_, &no_reads_);
    // From the first frame on, whether or not the web port opens: the frames are there once it does.
    no_reads_.start(bus);
    api_->addRoutes(router_);
}

WebUi::~WebUi() { stop(); }

Status WebUi::start() {
    boost::system::error_code ec;
    const auto address = boost::asio::ip::make_address(options_.bind, ec);
    if (ec) return invalidArgument("web: '" + options_.bind + "' is not an IP address");
    web::HttpServerOptions ho;
    ho.host_names = hostNames(store_);
    if (options_.https) {
        auto tls = tlsContext(ho.host_names);
        if (!tls) {
            // The plant asked for HTTPS: serving plain HTTP instead would send its passwords in
            // clear text. The web port stays closed; Modbus and the stream serve on.
            problem_ = tls.error().message;
            if (options_.log_event) {
                options_.log_event(server::EventLevel::Error, "web",
                                   "the web UI is not served: HTTPS cannot start: " + problem_ +
                                       " (fix the files or the settings web.tls_certificate and web.tls_key, "
                                       "then restart; docs/security.md \"HTTPS\")");
            }
            return Done{};
        }
        ho.tls = std::move(*tls);
    }
    server_ = std::make_unique<web::HttpServer>(
        io_, router_, &live_, boost::asio::ip::tcp::endpoint(address, static_cast<unsigned short>(options_.port)), ho);
    if (auto s = server_->start(); !s) return s;
    live_.start();
    announceSetupCode();
    return Done{};
}

Expected<std::shared_ptr<boost::asio::ssl::context>> WebUi::tlsContext(const std::vector<std::string>& host_names) {
    const auto now = std::chrono::system_clock::now();
    const auto log = [this](server::EventLevel level, const std::string& text) {
        if (options_.log_event) options_.log_event(level, "web", text);
    };
    web::TlsFiles files = options_.tls;
    if (files.certificate.empty() != files.key.empty()) {
        return invalidArgument("web.tls_certificate and web.tls_key go together: both set (the plant's pair) or "
                               "both empty (the reader's self-signed pair)");
    }
    if (files.certificate.empty()) {
        files = options_.tls_self_signed;
        // This machine's name first: the certificate's CN.
        std::vector<std::string> names{thisHostName()};
        names.insert(names.end(), host_names.begin(), host_names.end());
        if (options_.bind != "0.0.0.0" && options_.bind != "::") names.push_back(options_.bind);
        auto made = web::ensureSelfSignedPair(files, web::certificateNames(names), now);
        if (!made) return made.error();
        if (*made)
            log(server::EventLevel::Info, "made a self-signed TLS certificate for the web port: " + files.certificate);
    }
    auto identity = web::loadTlsIdentity(files, now);
    if (!identity) return identity.error();
    for (const auto& warning : identity->warnings)
        log(server::EventLevel::Warning, "HTTPS: " + warning);
    auto context = web::makeTlsContext(*identity);
    if (!context) return context.error();
    log(server::EventLevel::Info, "HTTPS with " + files.certificate + " (" + identity->subject +
                                      "), SHA-256 fingerprint " + identity->fingerprint_sha256);
    return context;
}

void WebUi::announceSetupCode() {
    const std::string code = auth_.setupCode();
    if (code.empty()) return;
    std::string where;
    if (!options_.setup_code_file.empty()) {
        const int fd = ::open(options_.setup_code_file.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0600);
        const std::string line = code + "\n";
        if (fd >= 0 && ::write(fd, line.data(), line.size()) == static_cast<ssize_t>(line.size())) {
            where = " (also in " + options_.setup_code_file + ")";
        }
        if (fd >= 0) ::close(fd);
    }
    if (options_.log_event) {
        options_.log_event(server::EventLevel::Warning, "web",
                           "no account exists yet: open the web UI and set up the admin with the one-time "
                           "setup code: " +
                               code + where);
    }
}

void WebUi::stop() {
    if (server_) server_->stop();
    live_.stop();
    no_reads_.stop();
}

int WebUi::port() const { return server_ ? server_->localEndpoint().port() : 0; }

web::HttpServerStats WebUi::stats() const { return server_ ? server_->stats() : web::HttpServerStats{}; }

} // namespace fima::app
