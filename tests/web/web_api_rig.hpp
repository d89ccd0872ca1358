// The web API served for real on 127.0.0.1 (an ephemeral port) over a fresh store in a temporary
// folder, PBKDF2 at 1000 rounds: the fixture the API suites share. The administrator (kPassword)
// is set up at the start, or, where a suite clears admin_at_start_, by its first admin(). A suite
// - adds what its routes need to the backend in configure() (the store, "test" as the version and
//   "sim" as the stream are set),
// - changes the store before the API reads it in beforeApi() (a setting read at start), where it
//   may also set no_reads_ (a buffer it owns) and server_options_,
// - sets with_live_view_ in its constructor for a live view on bus_ (the bus and the view also in
//   the backend, as the reader has them).
// TearDown stops the server and releases it, the router, the API and the live view, so a suite's
// own members (a no-read buffer, hooks' state) outlive everything that uses them.
#pragma once

#include <gtest/gtest.h>

#include <memory>
#include <thread>
#include <utility>

#include <boost/asio/executor_work_guard.hpp>
#include <boost/asio/io_context.hpp>
#include <boost/asio/ip/address.hpp>

#include "server/pipeline/result_bus.hpp"
#include "server/store/store.hpp"
#include "tests/support/store_test_support.hpp"
#include "tests/web/web_test_client.hpp"
#include "web/authenticator.hpp"
#include "web/http_server.hpp"
#include "web/live_view.hpp"
#include "web/router.hpp"
#include "web/web_api.hpp"

namespace fima::web::testing {

class WebApiRig : public ::testing::Test {
  protected:
    void SetUp() override {
        auto opened = server::Store::open(dir_.file("fima.db"));
        ASSERT_TRUE(opened) << opened.error().message;
        store_ = std::move(*opened);
        beforeApi();
        if (HasFatalFailure()) return;
        AuthOptions ao;
        ao.pbkdf2_iterations = 1000;
        auth_ = std::make_unique<Authenticator>(*store_, ao);
        WebBackend b;
        b.store = store_.get();
        b.stream = "sim";
        b.version = "test";
        if (with_live_view_) {
            live_ = std::make_unique<LiveView>(bus_, LiveViewOptions{});
            b.bus = &bus_;
            b.live = live_.get();
        }
        configure(b);
        api_ = std::make_unique<WebApi>(std::move(b), *auth_, no_reads_);
        router_ = std::make_unique<Router>(*auth_);
        api_->addRoutes(*router_);
        server_ = std::make_unique<HttpServer>(
            io_, *router_, live_.get(), boost::asio::ip::tcp::endpoint(boost::asio::ip::make_address("127.0.0.1"), 0),
            server_options_);
        ASSERT_TRUE(server_->start());
        io_thread_ = std::thread([this] { io_.run(); });
        if (admin_at_start_) {
            (void)admin();
            ASSERT_FALSE(HasFailure()) << "the administrator's setup";
        }
    }

    void TearDown() override {
        if (server_) server_->stop();
        work_.reset();
        io_.stop();
        if (io_thread_.joinable()) io_thread_.join();
        server_.reset();
        router_.reset();
        api_.reset();
        live_.reset();
    }

    virtual void beforeApi() {}
    virtual void configure(WebBackend& /*backend*/) {}

    [[nodiscard]] WebClient client() const { return WebClient(server_->localEndpoint().port()); }
    // A client logged in as the administrator: the first call sets the administrator up (with the
    // setup code), the later ones log in.
    WebClient admin() {
        WebClient c = client();
        if (!admin_set_up_) {
            EXPECT_EQ(
                c.post("/api/auth/setup", {{"user", "admin"}, {"password", kPassword}, {"code", auth_->setupCode()}})
                    .status,
                201);
            admin_set_up_ = true;
        } else {
            const Reply r = c.post("/api/auth/login", {{"user", "admin"}, {"password", kPassword}});
            EXPECT_EQ(r.status, 200) << r.body;
        }
        return c;
    }

    bool admin_at_start_ = true;
    bool admin_set_up_ = false;
    bool with_live_view_ = false;
    server::NoReadBuffer* no_reads_ = nullptr;
    HttpServerOptions server_options_;

    server::testing::TempDir dir_;
    std::unique_ptr<server::Store> store_;
    server::ResultBus bus_;
    std::unique_ptr<Authenticator> auth_;
    std::unique_ptr<LiveView> live_;
    std::unique_ptr<WebApi> api_;
    std::unique_ptr<Router> router_;
    boost::asio::io_context io_;
    boost::asio::executor_work_guard<boost::asio::io_context::executor_type> work_ = boost::asio::make_work_guard(io_);
    std::unique_ptr<HttpServer> server_;
    std::thread io_thread_;
};

} // namespace fima::web::testing
