#include "web/api/calibrations.hpp"

#include <limits>
#include <opencv2/imgcodecs.hpp>

#include "core/common/image_decode.hpp"
#include "server/store/calibration_json.hpp"

namespace fima::web {
namespace {

using nlohmann::json;
using namespace api; // NOLINT(google-build-using-namespace): the shared request helpers

// The store's summary (the one `fima config calibration list` shows), with the record's fields.
json calibrationSummary(const server::CalibrationRecord& r) {
    json j{{"id", r.id}, {"name", r.name}, {"active", r.active}, {"created_ms", r.created_ms}};
    const server::CalibrationSummary s = server::summarizeCalibration(r.calibration);
    j["summary"] = server::describe(s);
    if (!s.usable) {
        j["problem"] = s.problem;
        return j;
    }
    j["image_size"] = {{"width", s.width}, {"height", s.height}};
    j["rms_px"] = s.rms_px;
    j["fx"] = s.fx;
    j["fy"] = s.fy;
    return j;
}

} // namespace

void CalibrationsApi::addRoutes(Router& r) {
    using V = http::verb;
    r.add(V::get, "/api/calibrations", Access::Viewer, ctx_.handler(*this, &CalibrationsApi::listCalibrations));
    r.add(V::post, "/api/calibrations", Access::Admin, ctx_.handler(*this, &CalibrationsApi::uploadCalibration),
          kUploadLimit);
    r.add(V::get, "/api/calibrations/{id}", Access::Viewer, ctx_.handler(*this, &CalibrationsApi::downloadCalibration));
    r.add(V::post, "/api/calibrations/{id}/activate", Access::Admin,
          ctx_.handler(*this, &CalibrationsApi::activateCalibration));
    r.add(V::delete_, "/api/calibrations/{id}", Access::Admin,
          ctx_.handler(*this, &CalibrationsApi::deleteCalibration));
    r.add(V::get, "/api/calibration/wizard", Access::Viewer, ctx_.handler(*this, &CalibrationsApi::wizardState));
    r.add(V::post, "/api/calibration/wizard/start", Access::Admin, ctx_.handler(*this, &CalibrationsApi::wizardStart));
    r.add(V::post, "/api/calibration/wizard/capture", Access::Admin,
          ctx_.handler(*this, &CalibrationsApi::wizardCapture));
    r.add(V::post, "/api/calibration/wizard/upload", Access::Admin, ctx_.handler(*this, &CalibrationsApi::wizardUpload),
          kUploadLimit);
    r.add(V::delete_, "/api/calibration/wizard/views/{id}", Access::Admin,
          ctx_.handler(*this, &CalibrationsApi::wizardDeleteView));
    r.add(V::post, "/api/calibration/wizard/compute", Access::Admin,
          ctx_.handler(*this, &CalibrationsApi::wizardCompute));
    r.add(V::post, "/api/calibration/wizard/accept", Access::Admin,
          ctx_.handler(*this, &CalibrationsApi::wizardAccept));
    r.add(V::get, "/api/calibration/wizard/result", Access::Viewer,
          ctx_.handler(*this, &CalibrationsApi::wizardResult));
}

Response CalibrationsApi::listCalibrations(RequestContext& /*ctx*/) {
    auto list = ctx_.backend().store->calibrations();
    if (!list) return ctx_.fromError(list.error());
    json out = json::array();
    for (const auto& c : *list)
        out.push_back(calibrationSummary(c));
    return jsonResponse({{"calibrations", out}});
}

Response CalibrationsApi::uploadCalibration(RequestContext& ctx) {
    auto body = ctx.json();
    if (!body) return ctx_.fromError(body.error());
    auto name = stringField(*body, "name");
    if (!name) return ctx_.fromError(name.error());
    if (!body->contains("calibration")) return errorResponse(http::status::bad_request, "'calibration': required");
    const bool activate = body->value("activate", false);
    auto id = ctx_.backend().store->addCalibration(*name, (*body)["calibration"], activate);
    if (!id) return ctx_.fromError(id.error());
    ctx_.audit(server::EventLevel::Info, "'" + ctx.principal->user + "' added calibration " + std::to_string(*id) +
                                             " '" + *name + "'" + (activate ? " as the active one" : ""));
    if (activate) ctx_.notifyCalibration();
    return jsonResponse({{"id", *id}, {"name", *name}, {"active", activate}}, http::status::created);
}

namespace {
// "3 'bench'" for the audit trail ("3" alone when the store cannot say).
std::string calibrationLabel(const server::Store& store, std::int64_t id) {
    auto c = store.calibration(id);
    return std::to_string(id) + (c ? " '" + c->name + "'" : "");
}

std::optional<std::int64_t> idParam(const RequestContext& ctx) {
    const auto id = parseInt(ctx.param("id"));
    if (!id || *id < 1) return std::nullopt;
    return id;
}
} // namespace

Response CalibrationsApi::downloadCalibration(RequestContext& ctx) {
    const auto id = idParam(ctx);
    if (!id) return errorResponse(http::status::not_found, "no calibration '" + ctx.param("id") + "'");
    auto c = ctx_.backend().store->calibration(*id);
    if (!c) return errorResponse(http::status::not_found, c.error().message);
    return fileResponse(c->calibration.dump(2) + "\n", "application/json", fileStem(c->name) + ".json");
}

Response CalibrationsApi::activateCalibration(RequestContext& ctx) {
    const auto id = idParam(ctx);
    if (!id) return errorResponse(http::status::not_found, "no calibration '" + ctx.param("id") + "'");
    if (auto s = ctx_.backend().store->activateCalibration(*id); !s) return ctx_.fromError(s.error());
    ctx_.audit(server::EventLevel::Info,
               "'" + ctx.principal->user + "' activated calibration " + calibrationLabel(*ctx_.backend().store, *id));
    ctx_.notifyCalibration();
    return jsonResponse({{"ok", true}, {"applies", "live"}});
}

Response CalibrationsApi::deleteCalibration(RequestContext& ctx) {
    const auto id = idParam(ctx);
    if (!id) return errorResponse(http::status::not_found, "no calibration '" + ctx.param("id") + "'");
    const std::string label = calibrationLabel(*ctx_.backend().store, *id); // before it is gone
    if (auto s = ctx_.backend().store->deleteCalibration(*id); !s) return ctx_.fromError(s.error());
    ctx_.audit(server::EventLevel::Info, "'" + ctx.principal->user + "' deleted calibration " + label);
    ctx_.notifyCalibration();
    return ok();
}

// The calibration wizard (its state: web/api/calibration_wizard.hpp).

Response CalibrationsApi::wizardState(RequestContext& /*ctx*/) { return jsonResponse(wizard_.state()); }

Response CalibrationsApi::wizardStart(RequestContext& ctx) {
    calib::BoardSpec spec;
    if (!ctx.request.body().empty()) {
        auto body = ctx.json();
        if (!body) return ctx_.fromError(body.error());
        if (body->contains("board")) {
            auto text = stringField(*body, "board");
            if (!text) return ctx_.fromError(text.error());
            auto parsed = calib::parseBoardSpec(*text);
            if (!parsed) return errorResponse(http::status::bad_request, parsed.error().message);
            spec = *parsed;
        }
    }
    wizard_.start(spec);
    return jsonResponse(wizard_.state());
}

Response CalibrationsApi::addWizardView(cv::Mat gray, std::string source) {
    auto id = wizard_.addView(std::move(gray), std::move(source));
    if (!id) return ctx_.fromError(id.error());
    json j = wizard_.state();
    j["added"] = *id;
    return jsonResponse(j, http::status::created);
}

Response CalibrationsApi::wizardCapture(RequestContext& /*ctx*/) {
    const server::ResultPtr r = ctx_.backend().bus ? ctx_.backend().bus->latest(ctx_.backend().stream) : nullptr;
    if (!r || r->frame.gray.empty())
        return errorResponse(http::status::conflict, "no camera frame yet: is the camera running?");
    return addWizardView(r->frame.gray.clone(), "camera");
}

Response CalibrationsApi::wizardUpload(RequestContext& ctx) {
    const auto& body = ctx.request.body();
    if (body.empty()) return errorResponse(http::status::bad_request, "the body must be a PNG or JPEG image");
    // The header's size checked before OpenCV allocates (core/common/image_decode.hpp).
    auto image =
        decodeImage(std::span(reinterpret_cast<const std::uint8_t*>(body.data()), body.size()), cv::IMREAD_GRAYSCALE);
    if (!image)
        return errorResponse(http::status::bad_request,
                             "the body is not an image this reader takes: " + image.error().message);
    const std::string name = ctx.queryValue("name") ? ctx.queryValue("name")->substr(0, 100) : "upload";
    return addWizardView(std::move(*image), name);
}

Response CalibrationsApi::wizardDeleteView(RequestContext& ctx) {
    const auto id = parseInt(ctx.param("id"));
    if (!id || *id < 0 || *id > std::numeric_limits<int>::max() || !wizard_.deleteView(static_cast<int>(*id)))
        return errorResponse(http::status::not_found, "no view '" + ctx.param("id") + "'");
    return jsonResponse(wizard_.state());
}

Response CalibrationsApi::wizardCompute(RequestContext& /*ctx*/) {
    auto kept = wizard_.compute();
    if (!kept) return errorResponse(http::status::bad_request, kept.error().message);
    if (!*kept) return errorResponse(http::status::conflict, "the views changed during the computation: compute again");
    return jsonResponse(wizard_.state());
}

Response CalibrationsApi::wizardAccept(RequestContext& ctx) {
    auto body = ctx.json();
    if (!body) return ctx_.fromError(body.error());
    auto name = stringField(*body, "name");
    if (!name) return ctx_.fromError(name.error());
    const auto file = wizard_.resultFile();
    if (!file) return errorResponse(http::status::conflict, "compute a calibration first");
    const bool activate = body->value("activate", true);
    auto id = ctx_.backend().store->addCalibration(*name, *file, activate);
    if (!id) return ctx_.fromError(id.error());
    ctx_.audit(server::EventLevel::Info, "'" + ctx.principal->user + "' added the wizard's calibration as " +
                                             std::to_string(*id) + " '" + *name + "'" +
                                             (activate ? ", the active one" : ""));
    if (activate) ctx_.notifyCalibration();
    return jsonResponse({{"id", *id}, {"name", *name}, {"applies", "live"}}, http::status::created);
}

Response CalibrationsApi::wizardResult(RequestContext& /*ctx*/) {
    const auto file = wizard_.resultFile();
    if (!file) return errorResponse(http::status::not_found, "no computed calibration");
    return fileResponse(file->dump(2) + "\n", "application/json", "calibration.json");
}

} // namespace fima::web
