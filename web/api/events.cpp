#include "web/api/events.hpp"

namespace fima::web {
namespace {

using nlohmann::json;
using namespace api; // NOLINT(google-build-using-namespace): the shared request helpers

Expected<server::EventFilter> eventFilter(const RequestContext& ctx, int default_limit) {
    server::EventFilter f;
    f.limit = default_limit;
    if (const auto* level = ctx.queryValue("level"); level && !level->empty()) {
        const auto l = server::parseEventLevel(*level);
        if (!l) return invalidArgument("level: one of debug, info, warning, error");
        f.min_level = *l;
    }
    if (const auto* source = ctx.queryValue("source")) f.source = *source;
    for (const auto& [name, field] : {std::pair{"from_ms", &f.from_ms}, std::pair{"to_ms", &f.to_ms}}) {
        if (const auto* v = ctx.queryValue(name); v && !v->empty()) {
            const auto n = parseInt(*v);
            if (!n) return invalidArgument(std::string(name) + ": an integer (ms since 1970)");
            *field = *n;
        }
    }
    if (const auto* v = ctx.queryValue("limit"); v && !v->empty()) {
        const auto n = parseInt(*v);
        if (!n || *n < 1 || *n > 100000) return invalidArgument("limit: an integer from 1 to 100000");
        f.limit = static_cast<int>(*n);
    }
    return f;
}

bool containsFolded(std::string_view text, std::string_view needle) {
    if (needle.empty()) return true;
    const auto lower = [](unsigned char c) { return static_cast<char>(std::tolower(c)); };
    return std::search(text.begin(), text.end(), needle.begin(), needle.end(),
                       [&](char a, char b) { return lower(a) == lower(b); }) != text.end();
}

json eventJson(const server::LogEvent& e) {
    json j{{"id", e.id},
           {"time_ms", e.time_ms},
           {"time_utc", server::utcTime(e.time_ms)},
           {"level", server::eventLevelName(e.level)},
           {"source", e.source},
           {"message", e.message}};
    if (e.data) j["data"] = *e.data;
    return j;
}

} // namespace

void EventsApi::addRoutes(Router& r) {
    using V = http::verb;
    r.add(V::get, "/api/events", Access::Viewer, ctx_.handler(*this, &EventsApi::listEvents));
    r.add(V::get, "/api/events/export", Access::Viewer, ctx_.handler(*this, &EventsApi::exportEvents));
}

Response EventsApi::listEvents(RequestContext& ctx) {
    auto filter = eventFilter(ctx, 200);
    if (!filter) return ctx_.fromError(filter.error());
    const std::string q = ctx.queryValue("q") ? *ctx.queryValue("q") : "";
    // A text search looks through the newest 10000 matching the other filters, then keeps `limit`.
    const int limit = filter->limit;
    if (!q.empty()) filter->limit = std::max(limit, 10000);
    auto events = ctx_.backend().store->events(*filter);
    if (!events) return ctx_.fromError(events.error());
    json out = json::array();
    for (const auto& e : *events) {
        if (static_cast<int>(out.size()) >= limit) break;
        if (!containsFolded(e.message, q) && !containsFolded(e.source, q)) continue;
        out.push_back(eventJson(e));
    }
    return jsonResponse({{"events", out}});
}

Response EventsApi::exportEvents(RequestContext& ctx) {
    auto filter = eventFilter(ctx, 100000);
    if (!filter) return ctx_.fromError(filter.error());
    filter->oldest_first = true;
    const std::string format = ctx.queryValue("format") ? *ctx.queryValue("format") : "csv";
    server::EventExportFormat f = server::EventExportFormat::Csv;
    if (format == "jsonl") {
        f = server::EventExportFormat::JsonLines;
    } else if (format != "csv") {
        return errorResponse(http::status::bad_request, "format: csv or jsonl");
    }
    auto text = ctx_.backend().store->exportEvents(*filter, f);
    if (!text) return ctx_.fromError(text.error());
    return fileResponse(std::move(*text), format == "csv" ? "text/csv" : "application/x-ndjson",
                        "fima-events." + format);
}

} // namespace fima::web
