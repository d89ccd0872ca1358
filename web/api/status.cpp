#include "web/api/status.hpp"

#include "server/pipeline/frame_result_json.hpp"

namespace fima::web {
namespace {

using nlohmann::json;

} // namespace

void StatusApi::addRoutes(Router& r) {
    using V = http::verb;
    r.add(V::get, "/api/status", Access::Viewer, ctx_.handler(*this, &StatusApi::status));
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

Response StatusApi::latestResult(RequestContext& /*ctx*/) {
    const server::ResultPtr r = ctx_.backend().bus ? ctx_.backend().bus->latest(ctx_.backend().stream) : nullptr;
    return jsonResponse({{"result", r ? server::frameResultJson(*r) : json(nullptr)}});
}

Response StatusApi::liveSocket(RequestContext& /*ctx*/) {
    Response res = errorResponse(http::status::upgrade_required, "the live view is a WebSocket: connect with Upgrade");
    res.set(http::field::upgrade, "websocket");
    return res;
}

} // namespace fima::web
