#include "web/api/status.hpp"

#include "server/pipeline/frame_result_json.hpp"

namespace fima::web {
namespace {

using nlohmann::json;

} // namespace

void StatusApi::addRoutes(Router& r) {
    using V = http::verb;
    r.add(V::get, "/api/status", Access::Viewer, ctx_.handler(*this, &StatusApi::status));
    r.add(V::get, "/api/cameras", Access::Viewer, ctx_.handler(*this, &StatusApi::cameras));
    r.add(V::get, "/api/result/latest", Access::Viewer, ctx_.handler(*this, &StatusApi::latestResult));
    r.add(V::get, "/api/live", Access::Viewer, ctx_.handler(*this, &StatusApi::liveSocket));
}

Response StatusApi::status(RequestContext& /*ctx*/) {
    json j{{"version", ctx_.backend().version}};
    j["service"] = ctx_.backend().status ? ctx_.backend().status() : json::object();
    auto counters = ctx_.backend().store->counters();
    if (!counters) return ctx_.fromError(counters.error());
    j["counters"] = *counters;
    if (ctx_.backend().live) {
        const auto ls = ctx_.backend().live->stats();
        j["live_view"] = {{"messages", ls.messages}, {"bus_dropped", ls.bus_dropped}, {"viewers", ls.viewers}};
    }
    return jsonResponse(j);
}

// Every camera the reader runs, by number and name (the live view's camera selector).
Response StatusApi::cameras(RequestContext& /*ctx*/) {
    json list = json::array();
    const auto& names = ctx_.cameras();
    for (std::size_t i = 0; i < names.size(); ++i)
        list.push_back({{"number", i + 1}, {"name", names[i]}});
    return jsonResponse({{"cameras", std::move(list)}});
}

// ?camera=K (1..N, camera 1 without it): that camera's latest result.
Response StatusApi::latestResult(RequestContext& ctx) {
    const auto camera = parseCameraNumber(ctx.queryValue("camera"), ctx_.cameras().size());
    if (!camera) return ctx_.fromError(camera.error());
    const std::string& stream = ctx_.cameras()[static_cast<std::size_t>(*camera - 1)];
    const server::ResultPtr r = ctx_.backend().bus ? ctx_.backend().bus->latest(stream) : nullptr;
    return jsonResponse({{"result", r ? server::frameResultJson(*r) : json(nullptr)}});
}

Response StatusApi::liveSocket(RequestContext& /*ctx*/) {
    Response res = errorResponse(http::status::upgrade_required, "the live view is a WebSocket: connect with Upgrade");
    res.set(http::field::upgrade, "websocket");
    return res;
}

} // namespace fima::web
