#include "web/api/events.hpp"

#include <algorithm>

namespace fima::web {
namespace {

using nlohmann::json;
using namespace api; // NOLINT(google-build-using-namespace): the shared request helpers

// The times a range may name: 1970 to the end of 9999 (what a date picker can give), so that no
// arithmetic on them overflows and a typo such as a time in seconds or microseconds is refused.
constexpr std::int64_t kLatestMs = 253'402'300'799'999;
constexpr std::size_t kMaxSearchBytes = 200;

// A paging cursor, "<time_ms>.<id>" as a page's answer gave it.
Expected<server::EventCursor> parseCursor(std::string_view name, std::string_view text) {
    const auto bad = [&] {
        return invalidArgument(std::string(name) + ": a cursor as a page of events gave it (\"older\" or \"newer\")");
    };
    const auto dot = text.find('.');
    if (dot == std::string_view::npos || text.size() > 40) return bad();
    const auto time_ms = parseInt(text.substr(0, dot));
    const auto id = parseInt(text.substr(dot + 1));
    if (!time_ms || !id || *time_ms < 0 || *time_ms > kLatestMs || *id < 1) return bad();
    return server::EventCursor{*time_ms, *id};
}

std::string cursorText(const server::LogEvent& e) { return std::to_string(e.time_ms) + "." + std::to_string(e.id); }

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
            if (!n || *n < 0 || *n > kLatestMs)
                return invalidArgument(std::string(name) + ": a time in ms since 1970 (UTC), up to the year 9999");
            *field = *n;
        }
    }
    if (f.from_ms && f.to_ms && *f.from_ms > *f.to_ms) return invalidArgument("from_ms: after to_ms (from <= to)");
    if (const auto* q = ctx.queryValue("q")) {
        if (q->size() > kMaxSearchBytes)
            return invalidArgument("q: at most " + std::to_string(kMaxSearchBytes) + " bytes");
        f.text = *q;
    }
    if (const auto* v = ctx.queryValue("limit"); v && !v->empty()) {
        const auto n = parseInt(*v);
        if (!n || *n < 1 || *n > 100000) return invalidArgument("limit: an integer from 1 to 100000");
        f.limit = static_cast<int>(*n);
    }
    return f;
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

// One page, newest first: the newest (no cursor), the one older than `before`, or the one newer
// than `after` (read oldest first from it, then turned). A page reads one event more than it
// shows, to know whether there is another page that way; the other way there is one whenever a
// cursor was given (the page it came from).
Response EventsApi::listEvents(RequestContext& ctx) {
    auto filter = eventFilter(ctx, 200);
    if (!filter) return ctx_.fromError(filter.error());
    for (const auto& [name, field] : {std::pair{"before", &filter->before}, std::pair{"after", &filter->after}}) {
        if (const auto* v = ctx.queryValue(name); v && !v->empty()) {
            auto cursor = parseCursor(name, *v);
            if (!cursor) return ctx_.fromError(cursor.error());
            *field = *cursor;
        }
    }
    if (filter->before && filter->after)
        return errorResponse(http::status::bad_request, "before and after: one of them");
    const int limit = filter->limit;
    filter->limit = limit + 1;
    filter->oldest_first = filter->after.has_value();
    auto events = ctx_.backend().store->events(*filter);
    if (!events) return ctx_.fromError(events.error());
    auto total = ctx_.backend().store->countEvents(*filter);
    if (!total) return ctx_.fromError(total.error());
    const bool more = static_cast<int>(events->size()) > limit;
    if (more) events->pop_back();
    if (filter->oldest_first) std::reverse(events->begin(), events->end());
    json out = json::array();
    for (const auto& e : *events)
        out.push_back(eventJson(e));
    const bool older = filter->after ? !events->empty() : more;
    const bool newer = filter->after ? more : filter->before && !events->empty();
    return jsonResponse({{"events", out},
                         {"total", *total},
                         {"older", older ? json(cursorText(events->back())) : json()},
                         {"newer", newer ? json(cursorText(events->front())) : json()}});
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
