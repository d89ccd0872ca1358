#include "app/web_ui.hpp"

#include <fcntl.h>
#include <unistd.h>

#include <algorithm>
#include <array>

#include <boost/asio/ip/address.hpp>

#include "app/version.hpp"

namespace fima::app {
namespace {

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
    std::array<char, 256> host{};
    if (gethostname(host.data(), host.size() - 1) == 0 && host[0] != '\0') names.emplace_back(host.data());
    return names;
}

} // namespace

WebUi::WebUi(boost::asio::io_context& io, server::Store& store, server::ResultBus& bus, WebUiOptions options)
    : io_(io), store_(store), options_(std::move(options)), auth_(store), live_(bus, web::liveViewOptions(store)),
      router_(auth_) {
    web::WebBackend backend;
    backend.store = &store_;
    backend.bus = &bus;
    backend.stream = options_.stream;
    backend.live = &live_;
    backend.version = kVersion;
    backend.status = options_.status;
    backend.apply_settings = options_.apply_settings;
    backend.change_camera_format = options_.change_camera_format;
    backend.calibration_changed = options_.calibration_changed;
    backend.log_event = options_.log_event;
    backend.setup_done = [file = options_.setup_code_file] {
        if (!file.empty()) ::unlink(file.c_str());
    };
    api_ = std::make_unique<web::WebApi>(std::move(backend), auth_);
    api_->addRoutes(router_);
}

WebUi::~WebUi() { stop(); }

Status WebUi::start() {
    boost::system::error_code ec;
    const auto address = boost::asio::ip::make_address(options_.bind, ec);
    if (ec) return invalidArgument("web: '" + options_.bind + "' is not an IP address");
    web::HttpServerOptions ho;
    ho.host_names = hostNames(store_);
    server_ = std::make_unique<web::HttpServer>(
        io_, router_, &live_, boost::asio::ip::tcp::endpoint(address, static_cast<unsigned short>(options_.port)), ho);
    if (auto s = server_->start(); !s) return s;
    live_.start();
    announceSetupCode();
    return Done{};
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
}

int WebUi::port() const { return server_ ? server_->localEndpoint().port() : 0; }

web::HttpServerStats WebUi::stats() const { return server_ ? server_->stats() : web::HttpServerStats{}; }

} // namespace fima::app
