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
    json j{{"id", r.id}, {"name", r.name}, {"camera", r.camera}, {"active", r.active}, {"created_ms", r.created_ms}};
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

CalibrationsApi::CalibrationsApi(ApiContext& ctx) : ctx_(ctx) {
    for (std::size_t k = 0; k < ctx_.cameras().size(); ++k)
        wizards_.push_back(std::make_unique<CalibrationWizard>());
}

CalibrationWizard& CalibrationsApi::wizard(int camera) const {
    return *wizards_.at(static_cast<std::size_t>(camera - 1));
}

json CalibrationsApi::wizardJson(int camera) const {
    json j = wizard(camera).state();
    j["camera"] = camera;
    return j;
}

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
    r.add(V::get, "/api/calibration/wizard/views/{id}/thumbnail", Access::Viewer,
          ctx_.handler(*this, &CalibrationsApi::wizardThumbnail));
    r.add(V::post, "/api/calibration/wizard/compute", Access::Admin,
          ctx_.handler(*this, &CalibrationsApi::wizardCompute));
    r.add(V::post, "/api/calibration/wizard/accept", Access::Admin,
          ctx_.handler(*this, &CalibrationsApi::wizardAccept));
    r.add(V::get, "/api/calibration/wizard/result", Access::Viewer,
          ctx_.handler(*this, &CalibrationsApi::wizardResult));
}

// Every camera's calibrations, each naming its camera; ?camera=K: camera K's only.
Response CalibrationsApi::listCalibrations(RequestContext& ctx) {
    std::optional<int> only;
    if (ctx.queryValue("camera") != nullptr) {
        const auto camera = ctx_.requestCamera(ctx);
        if (!camera) return ctx_.fromError(camera.error());
        only = *camera;
    }
    auto list = ctx_.backend().store->calibrations();
    if (!list) return ctx_.fromError(list.error());
    json out = json::array();
    for (const auto& c : *list)
        if (!only || c.camera == *only) out.push_back(calibrationSummary(c));
    return jsonResponse({{"calibrations", out}});
}

// ?camera=K (camera 1 without it): a calibration of camera K.
Response CalibrationsApi::uploadCalibration(RequestContext& ctx) {
    const auto camera = ctx_.requestCamera(ctx);
    if (!camera) return ctx_.fromError(camera.error());
    auto body = ctx.json();
    if (!body) return ctx_.fromError(body.error());
    auto name = stringField(*body, "name");
    if (!name) return ctx_.fromError(name.error());
    if (!body->contains("calibration")) return errorResponse(http::status::bad_request, "'calibration': required");
    const bool activate = body->value("activate", false);
    auto id = ctx_.backend().store->addCalibration(*name, (*body)["calibration"], activate, *camera);
    if (!id) return ctx_.fromError(id.error());
    ctx_.audit(server::EventLevel::Info, "'" + ctx.principal->user + "' added calibration " + std::to_string(*id) +
                                             " '" + *name + "'" + ctx_.cameraSuffix(*camera, "for") +
                                             (activate ? " as the active one" : ""));
    if (activate) ctx_.notifyCalibration(*camera);
    return jsonResponse({{"id", *id}, {"name", *name}, {"camera", *camera}, {"active", activate}},
                        http::status::created);
}

namespace {
// "3 'bench'" for the audit trail ("3" alone when the store cannot say), and " of camera 2 (rear)"
// for a calibration of a camera other than 1.
std::string calibrationLabel(const ApiContext& ctx, const std::optional<server::CalibrationRecord>& c,
                             std::int64_t id) {
    return std::to_string(id) + (c ? " '" + c->name + "'" + ctx.cameraSuffix(c->camera) : "");
}

std::optional<server::CalibrationRecord> findCalibration(const server::Store& store, std::int64_t id) {
    auto c = store.calibration(id);
    if (!c) return std::nullopt;
    return std::move(*c);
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

// The active one of its own camera (the store keeps one active calibration per camera).
Response CalibrationsApi::activateCalibration(RequestContext& ctx) {
    const auto id = idParam(ctx);
    if (!id) return errorResponse(http::status::not_found, "no calibration '" + ctx.param("id") + "'");
    if (auto s = ctx_.backend().store->activateCalibration(*id); !s) return ctx_.fromError(s.error());
    const auto record = findCalibration(*ctx_.backend().store, *id);
    ctx_.audit(server::EventLevel::Info,
               "'" + ctx.principal->user + "' activated calibration " + calibrationLabel(ctx_, record, *id));
    ctx_.notifyCalibration(record ? record->camera : 0); // its camera; every camera's when the store cannot say
    json out{{"ok", true}, {"applies", "live"}};
    if (record) out["camera"] = record->camera;
    return jsonResponse(out);
}

Response CalibrationsApi::deleteCalibration(RequestContext& ctx) {
    const auto id = idParam(ctx);
    if (!id) return errorResponse(http::status::not_found, "no calibration '" + ctx.param("id") + "'");
    const auto record = findCalibration(*ctx_.backend().store, *id); // before it is gone
    if (auto s = ctx_.backend().store->deleteCalibration(*id); !s) return ctx_.fromError(s.error());
    ctx_.audit(server::EventLevel::Info,
               "'" + ctx.principal->user + "' deleted calibration " + calibrationLabel(ctx_, record, *id));
    ctx_.notifyCalibration(record ? record->camera : 0);
    return ok();
}

// The calibration wizards, one per camera, each chosen by ?camera=K (camera 1 without it; its
// state: web/api/calibration_wizard.hpp).

Response CalibrationsApi::wizardState(RequestContext& ctx) {
    const auto camera = ctx_.requestCamera(ctx);
    if (!camera) return ctx_.fromError(camera.error());
    return jsonResponse(wizardJson(*camera));
}

Response CalibrationsApi::wizardStart(RequestContext& ctx) {
    const auto camera = ctx_.requestCamera(ctx);
    if (!camera) return ctx_.fromError(camera.error());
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
    wizard(*camera).start(spec);
    return jsonResponse(wizardJson(*camera));
}

Response CalibrationsApi::addWizardView(int camera, cv::Mat gray, std::string source) {
    auto id = wizard(camera).addView(std::move(gray), std::move(source));
    if (!id) return ctx_.fromError(id.error());
    json j = wizardJson(camera);
    j["added"] = *id;
    return jsonResponse(j, http::status::created);
}

// Camera K's latest frame as a view of camera K's wizard.
Response CalibrationsApi::wizardCapture(RequestContext& ctx) {
    const auto camera = ctx_.requestCamera(ctx);
    if (!camera) return ctx_.fromError(camera.error());
    const std::string& stream = ctx_.cameras()[static_cast<std::size_t>(*camera - 1)];
    const server::ResultPtr r = ctx_.backend().bus ? ctx_.backend().bus->latest(stream) : nullptr;
    if (!r || r->frame.gray.empty())
        return errorResponse(http::status::conflict,
                             ctx_.cameras().size() == 1
                                 ? "no camera frame yet: is the camera running?"
                                 : "no frame of camera " + std::to_string(*camera) + " yet: is the camera running?");
    return addWizardView(*camera, r->frame.gray.clone(), "camera");
}

Response CalibrationsApi::wizardUpload(RequestContext& ctx) {
    const auto camera = ctx_.requestCamera(ctx);
    if (!camera) return ctx_.fromError(camera.error());
    const auto& body = ctx.request.body();
    if (body.empty()) return errorResponse(http::status::bad_request, "the body must be a PNG or JPEG image");
    // The header's size checked before OpenCV allocates (core/common/image_decode.hpp).
    auto image =
        decodeImage(std::span(reinterpret_cast<const std::uint8_t*>(body.data()), body.size()), cv::IMREAD_GRAYSCALE);
    if (!image)
        return errorResponse(http::status::bad_request,
                             "the body is not an image this reader takes: " + image.error().message);
    const std::string name = ctx.queryValue("name") ? ctx.queryValue("name")->substr(0, 100) : "upload";
    return addWizardView(*camera, std::move(*image), name);
}

Response CalibrationsApi::wizardDeleteView(RequestContext& ctx) {
    const auto camera = ctx_.requestCamera(ctx);
    if (!camera) return ctx_.fromError(camera.error());
    const auto id = parseInt(ctx.param("id"));
    if (!id || *id < 0 || *id > std::numeric_limits<int>::max() || !wizard(*camera).deleteView(static_cast<int>(*id)))
        return errorResponse(http::status::not_found, "no view '" + ctx.param("id") + "'");
    return jsonResponse(wizardJson(*camera));
}

// View {id}'s thumbnail with its corners drawn (CalibrationWizard::thumbnail), for the page's
// <img>: shown, not downloaded.
Response CalibrationsApi::wizardThumbnail(RequestContext& ctx) {
    const auto camera = ctx_.requestCamera(ctx);
    if (!camera) return ctx_.fromError(camera.error());
    const auto id = parseInt(ctx.param("id"));
    std::optional<std::string> jpeg;
    if (id && *id >= 0 && *id <= std::numeric_limits<int>::max())
        jpeg = wizard(*camera).thumbnail(static_cast<int>(*id));
    if (!jpeg || jpeg->empty()) return errorResponse(http::status::not_found, "no view '" + ctx.param("id") + "'");
    Response res{http::status::ok, 11};
    res.set(http::field::content_type, "image/jpeg");
    res.set(http::field::cache_control, "no-store");
    res.body() = std::move(*jpeg);
    return res;
}

Response CalibrationsApi::wizardCompute(RequestContext& ctx) {
    const auto camera = ctx_.requestCamera(ctx);
    if (!camera) return ctx_.fromError(camera.error());
    auto kept = wizard(*camera).compute();
    if (!kept) return errorResponse(http::status::bad_request, kept.error().message);
    if (!*kept) return errorResponse(http::status::conflict, "the views changed during the computation: compute again");
    return jsonResponse(wizardJson(*camera));
}

// Camera K's wizard's result, stored as a calibration of camera K: the active one unless the body
// says "activate": false (then the active calibration stays as it was).
Response CalibrationsApi::wizardAccept(RequestContext& ctx) {
    const auto camera = ctx_.requestCamera(ctx);
    if (!camera) return ctx_.fromError(camera.error());
    auto body = ctx.json();
    if (!body) return ctx_.fromError(body.error());
    auto name = stringField(*body, "name");
    if (!name) return ctx_.fromError(name.error());
    const auto file = wizard(*camera).resultFile();
    if (!file) return errorResponse(http::status::conflict, "compute a calibration first");
    const bool activate = body->value("activate", true);
    auto id = ctx_.backend().store->addCalibration(*name, *file, activate, *camera);
    if (!id) return ctx_.fromError(id.error());
    ctx_.audit(server::EventLevel::Info, "'" + ctx.principal->user + "' added the wizard's calibration as " +
                                             std::to_string(*id) + " '" + *name + "'" +
                                             ctx_.cameraSuffix(*camera, "for") + (activate ? ", the active one" : ""));
    if (activate) ctx_.notifyCalibration(*camera);
    return jsonResponse({{"id", *id}, {"name", *name}, {"camera", *camera}, {"active", activate}, {"applies", "live"}},
                        http::status::created);
}

Response CalibrationsApi::wizardResult(RequestContext& ctx) {
    const auto camera = ctx_.requestCamera(ctx);
    if (!camera) return ctx_.fromError(camera.error());
    const auto file = wizard(*camera).resultFile();
    if (!file) return errorResponse(http::status::not_found, "no computed calibration");
    // Camera 2's is calibration-rear.json (camera names are file-safe: docs/server.md).
    const std::string stem =
        *camera == 1 ? "calibration" : "calibration-" + fileStem(ctx_.cameras()[static_cast<std::size_t>(*camera - 1)]);
    return fileResponse(file->dump(2) + "\n", "application/json", stem + ".json");
}

} // namespace fima::web
