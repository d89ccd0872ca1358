#include "web/api/markers.hpp"

#include <optional>

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "core/calib/board.hpp"
#include "core/common/log_text.hpp"
#include "core/marker/marker.hpp"
#include "core/marker/marker_ids.hpp"
#include "core/marker/marker_render.hpp"
#include "server/store/settings.hpp"

namespace fima::web {
namespace {

using nlohmann::json;
using namespace api; // NOLINT(google-build-using-namespace): the shared request helpers
namespace setting = server::setting;

constexpr int kMaxWebRasterSide = 8192; // a marker PNG: 64 MB of gray pixels at most

std::string bytesToString(const std::vector<std::uint8_t>& bytes) { return {bytes.begin(), bytes.end()}; }

// While fleet.registry_topic is set, the registry is the fleet's (docs/fleet.md "Fleet registry"):
// its topic and the version applied last, or none when the registry is the reader's own.
std::optional<json> fleetManagement(const server::Store& store) {
    const std::string topic = store.get(setting::kFleetRegistryTopic);
    if (topic.empty()) return std::nullopt;
    auto record = store.fleetRegistryRecord();
    const bool applied = record && *record;
    const std::string version = applied ? "version " + (*record)->version : "no version applied yet";
    return json{{"topic", topic},
                {"version", applied ? json((*record)->version) : json(nullptr)},
                {"applied_at", applied ? json(server::utcTime((*record)->applied_ms)) : json(nullptr)},
                {"message", "the marker registry is managed by the fleet (topic " + topic + ", " + version +
                                "): edit the fleet's list"}};
}

// A change of the registry while the fleet manages it: 409 with the sentence, or none.
std::optional<Response> refuseWhileFleetManaged(const server::Store& store) {
    auto fleet = fleetManagement(store);
    if (!fleet) return std::nullopt;
    return errorResponse(http::status::conflict, (*fleet)["message"].get<std::string>());
}

} // namespace

void MarkersApi::addRoutes(Router& r) {
    using V = http::verb;
    r.add(V::get, "/api/markers", Access::Viewer, ctx_.handler(*this, &MarkersApi::listMarkers));
    r.add(V::post, "/api/markers", Access::Admin, ctx_.handler(*this, &MarkersApi::addMarker));
    r.add(V::post, "/api/markers/import", Access::Admin, ctx_.handler(*this, &MarkersApi::importMarkers), kCsvLimit);
    r.add(V::put, "/api/markers/{payload}", Access::Admin, ctx_.handler(*this, &MarkersApi::updateMarker));
    r.add(V::delete_, "/api/markers/{payload}", Access::Admin, ctx_.handler(*this, &MarkersApi::deleteMarker));
    r.add(V::get, "/api/generate/marker", Access::Viewer, ctx_.handler(*this, &MarkersApi::renderMarker));
    r.add(V::get, "/api/generate/board", Access::Viewer, ctx_.handler(*this, &MarkersApi::renderBoard));
}

Response MarkersApi::listMarkers(RequestContext& /*ctx*/) {
    auto list = ctx_.backend().store->markers();
    if (!list) return ctx_.fromError(list.error());
    const int k = static_cast<int>(ctx_.backend().store->get(setting::kDetectorIdCount));
    json out = json::array();
    for (const auto& m : *list) {
        json j{{"payload", m.payload},
               {"name", m.name},
               {"note", m.note},
               {"created_ms", m.created_ms},
               {"updated_ms", m.updated_ms}};
        if (auto ids = marker::markerIds(m.payload, k)) j["ids"] = {ids->top_right, ids->bottom_left};
        out.push_back(std::move(j));
    }
    json collisions = json::array();
    if (auto c = ctx_.backend().store->idCollisions(k)) {
        for (const auto& col : *c)
            collisions.push_back({{"ids", {col.ids.top_right, col.ids.bottom_left}}, {"payloads", col.payloads}});
    }
    // Every station's marker is printed at the one size the pose assumes (pattern.size_mm): the
    // registry's downloads and print views use it.
    auto fleet = fleetManagement(*ctx_.backend().store);
    return jsonResponse({{"markers", out},
                         {"id_count", k},
                         {"collisions", collisions},
                         {"size_mm", ctx_.backend().store->get(setting::kPatternSizeMm)},
                         {"fleet", fleet ? std::move(*fleet) : json(nullptr)}});
}

namespace {
Expected<server::MarkerEntry> markerFrom(const json& body, std::string payload) {
    if (!body.is_object()) return invalidArgument("the body must be a JSON object");
    server::MarkerEntry e;
    e.payload = std::move(payload);
    for (const auto& [field, target] : {std::pair{"name", &e.name}, std::pair{"note", &e.note}}) {
        if (!body.contains(field)) continue;
        if (!body[field].is_string()) return invalidArgument(std::string("'") + field + "': a string");
        *target = body[field].get<std::string>();
    }
    return e;
}
} // namespace

Response MarkersApi::addMarker(RequestContext& ctx) {
    if (auto refused = refuseWhileFleetManaged(*ctx_.backend().store)) return std::move(*refused);
    auto body = ctx.json();
    if (!body) return ctx_.fromError(body.error());
    auto payload = stringField(*body, "payload");
    if (!payload) return ctx_.fromError(payload.error());
    auto entry = markerFrom(*body, *payload);
    if (!entry) return ctx_.fromError(entry.error());
    if (auto s = ctx_.backend().store->addMarker(*entry); !s) {
        if (s.error().message.find("already") != std::string::npos)
            return errorResponse(http::status::conflict, s.error().message);
        return ctx_.fromError(s.error());
    }
    ctx_.audit(server::EventLevel::Info, "'" + ctx.principal->user + "' registered marker '" + entry->payload + "'");
    return jsonResponse({{"payload", entry->payload}}, http::status::created);
}

Response MarkersApi::updateMarker(RequestContext& ctx) {
    if (auto refused = refuseWhileFleetManaged(*ctx_.backend().store)) return std::move(*refused);
    auto body = ctx.json();
    if (!body) return ctx_.fromError(body.error());
    if (!body->is_object()) return errorResponse(http::status::bad_request, "the body must be a JSON object");
    for (const auto& [field, value] : body->items()) {
        if (field == "payload") {
            if (value.is_string() && value.get<std::string>() == ctx.param("payload")) continue;
            // The robot's controller knows the station by its payload (its ids follow from it):
            // another payload is another station, not an edit of this one.
            return errorResponse(http::status::bad_request,
                                 "payload: a marker's identity, not changed by an edit: delete the station and "
                                 "add the new payload (and print its marker)");
        }
        if (field != "name" && field != "note")
            return errorResponse(http::status::bad_request, "'" + logText(field, 64) +
                                                                "': not a field of a station "
                                                                "(name, note)");
    }
    auto existing = ctx_.backend().store->marker(ctx.param("payload"));
    if (!existing) return ctx_.fromError(existing.error());
    if (!*existing) return errorResponse(http::status::not_found, "no marker '" + ctx.param("payload") + "'");
    auto entry = markerFrom(*body, ctx.param("payload"));
    if (!entry) return ctx_.fromError(entry.error());
    if (!body->contains("name")) entry->name = (*existing)->name;
    if (!body->contains("note")) entry->note = (*existing)->note;
    if (auto s = ctx_.backend().store->updateMarker(*entry); !s) return ctx_.fromError(s.error());
    std::string what;
    if (entry->name != (*existing)->name)
        what += ": name '" + logText((*existing)->name, 64) + "' -> '" + logText(entry->name, 64) + "'";
    if (entry->note != (*existing)->note) what += what.empty() ? ": note changed" : ", note changed";
    ctx_.audit(server::EventLevel::Info, "'" + ctx.principal->user + "' changed marker '" + entry->payload + "'" +
                                             (what.empty() ? ": nothing" : what));
    return ok();
}

Response MarkersApi::deleteMarker(RequestContext& ctx) {
    if (auto refused = refuseWhileFleetManaged(*ctx_.backend().store)) return std::move(*refused);
    auto existing = ctx_.backend().store->marker(ctx.param("payload"));
    if (!existing) return ctx_.fromError(existing.error());
    if (!*existing) return errorResponse(http::status::not_found, "no marker '" + ctx.param("payload") + "'");
    if (auto s = ctx_.backend().store->deleteMarker(ctx.param("payload")); !s) return ctx_.fromError(s.error());
    ctx_.audit(server::EventLevel::Info, "'" + ctx.principal->user + "' deleted marker '" + ctx.param("payload") + "'");
    return ok();
}

Response MarkersApi::importMarkers(RequestContext& ctx) {
    if (auto refused = refuseWhileFleetManaged(*ctx_.backend().store)) return std::move(*refused);
    const auto* update = ctx.queryValue("update");
    const bool update_existing = update && (*update == "1" || *update == "true");
    auto report = ctx_.backend().store->importMarkersCsv(ctx.request.body(), update_existing);
    if (!report) return ctx_.fromError(report.error());
    ctx_.audit(server::EventLevel::Info, "'" + ctx.principal->user +
                                             "' imported markers: " + std::to_string(report->added) + " added, " +
                                             std::to_string(report->updated) + " updated");
    return jsonResponse({{"added", report->added}, {"updated", report->updated}});
}

Response MarkersApi::renderMarker(RequestContext& ctx) {
    const auto* payload = ctx.queryValue("payload");
    if (!payload || payload->empty()) return errorResponse(http::status::bad_request, "payload: required");
    marker::MarkerRequest req;
    req.payload = *payload;
    if (const auto* size = ctx.queryValue("size_mm")) {
        const auto v = parseDouble(*size);
        if (!v || *v < 5 || *v > 2000) return errorResponse(http::status::bad_request, "size_mm: 5 to 2000");
        req.size_mm = *v;
    }
    req.id_count = static_cast<int>(ctx_.backend().store->get(setting::kDetectorIdCount));
    const std::string format = ctx.queryValue("format") ? *ctx.queryValue("format") : "svg";
    double dpi = 300;
    if (const auto* d = ctx.queryValue("dpi")) {
        const auto v = parseDouble(*d);
        if (!v || *v < 72 || *v > 1200) return errorResponse(http::status::bad_request, "dpi: 72 to 1200");
        dpi = *v;
    }
    auto built = marker::buildMarker(req);
    if (!built) return errorResponse(http::status::bad_request, built.error().message);
    const std::string stem = fileStem(*payload);
    if (format == "svg") return fileResponse(marker::renderSvg(*built), "image/svg+xml", stem + ".svg");
    if (format == "pdf") {
        auto pdf = marker::renderPdf(*built);
        if (!pdf) return ctx_.fromError(pdf.error());
        return fileResponse(bytesToString(*pdf), "application/pdf", stem + ".pdf");
    }
    if (format == "png") {
        // Any viewer may ask: the raster is bounded so that no request takes more than 64 MB.
        auto gray = marker::rasterize(*built, dpi, kMaxWebRasterSide);
        if (!gray) return errorResponse(http::status::bad_request, gray.error().message);
        auto png = marker::encodePng(*gray, dpi);
        if (!png) return ctx_.fromError(png.error());
        return fileResponse(bytesToString(*png), "image/png", stem + ".png");
    }
    return errorResponse(http::status::bad_request, "format: svg, pdf or png");
}

Response MarkersApi::renderBoard(RequestContext& ctx) {
    const std::string spec_text = ctx.queryValue("spec") ? *ctx.queryValue("spec") : calib::formatBoardSpec({});
    auto spec = calib::parseBoardSpec(spec_text);
    if (!spec) return errorResponse(http::status::bad_request, spec.error().message);
    const std::string format = ctx.queryValue("format") ? *ctx.queryValue("format") : "pdf";
    if (format == "svg") {
        auto svg = calib::renderBoardSvg(*spec);
        if (!svg) return ctx_.fromError(svg.error());
        return fileResponse(std::move(*svg), "image/svg+xml", "charuco-board.svg");
    }
    if (format == "pdf") {
        auto pdf = calib::renderBoardPdf(*spec);
        if (!pdf) return ctx_.fromError(pdf.error());
        return fileResponse(bytesToString(*pdf), "application/pdf", "charuco-board.pdf");
    }
    if (format == "png") {
        auto raster = calib::rasterizeBoard(*spec, 4.0, 10);
        if (!raster) return errorResponse(http::status::bad_request, raster.error().message);
        auto png = marker::encodePng(raster->image, 4.0 * 25.4);
        if (!png) return ctx_.fromError(png.error());
        return fileResponse(bytesToString(*png), "image/png", "charuco-board.png");
    }
    return errorResponse(http::status::bad_request, "format: svg, pdf or png");
}

} // namespace fima::web
