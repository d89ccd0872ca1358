#include "app/web_ui.hpp"

#include <boost/asio/ip/address.hpp>

#include "app/version.hpp"

namespace fima::app {
namespace {

web::LiveViewOptions liveOptions(const server::Store& store) {
    web::LiveViewOptions o;
    if (auto v = store.settingInt("web.stream_fps")) o.stream_fps = static_cast<double>(*v);
    if (auto v = store.settingInt("web.stream_width")) o.stream_width = static_cast<int>(*v);
    if (auto v = store.settingInt("web.jpeg_quality")) o.jpeg_quality = static_cast<int>(*v);
    return o;
}

} // namespace

WebUi::WebUi(boost::asio::io_context& io, server::Store& store, server::ResultBus& bus, WebUiOptions options)
    : io_(io), store_(store), options_(std::move(options)), auth_(store), live_(bus, liveOptions(store)),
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
    api_ = std::make_unique<web::WebApi>(std::move(backend), auth_);
    api_->addRoutes(router_);
}

WebUi::~WebUi() { stop(); }

Status WebUi::start() {
    boost::system::error_code ec;
    const auto address = boost::asio::ip::make_address(options_.bind, ec);
    if (ec) return invalidArgument("web: '" + options_.bind + "' is not an IP address");
    server_ = std::make_unique<web::HttpServer>(
        io_, router_, &live_, boost::asio::ip::tcp::endpoint(address, static_cast<unsigned short>(options_.port)));
    if (auto s = server_->start(); !s) return s;
    live_.start();
    return Done{};
}

void WebUi::stop() {
    if (server_) server_->stop();
    live_.stop();
}

int WebUi::port() const { return server_ ? server_->localEndpoint().port() : 0; }

web::HttpServerStats WebUi::stats() const { return server_ ? server_->stats() : web::HttpServerStats{}; }

} // namespace fima::app
