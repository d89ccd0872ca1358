#include "web/api/no_reads.hpp"

#include <algorithm>
#include <cmath>
#include <vector>

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "core/common/image_decode.hpp"

namespace fima::web {
namespace {

using nlohmann::json;

// What GET /api/noreads/{file} serves of a frame.
enum class Part { Png, Json, Thumbnail };

struct FileName {
    std::uint64_t id = 0;
    Part part = Part::Png;
};

// "<id>.png", "<id>.json" or "<id>.jpg" (the thumbnail), the id 1 to 19 digits; none else.
std::optional<FileName> parseFileName(const std::string& name) {
    const auto dot = name.find('.');
    if (dot == 0 || dot == std::string::npos || dot > 19) return std::nullopt;
    if (!std::all_of(name.begin(), name.begin() + static_cast<std::ptrdiff_t>(dot),
                     [](char c) { return c >= '0' && c <= '9'; }))
        return std::nullopt;
    const std::string ext = name.substr(dot);
    FileName f;
    if (ext == ".png") {
        f.part = Part::Png;
    } else if (ext == ".json") {
        f.part = Part::Json;
    } else if (ext == ".jpg") {
        f.part = Part::Thumbnail;
    } else {
        return std::nullopt;
    }
    f.id = std::stoull(name.substr(0, dot));
    return f;
}

// An image answer: one id's image never changes, so the browser may keep it (its own cache only:
// it is behind a login).
Response imageResponse(std::string body, const char* type) {
    Response res{http::status::ok, 11};
    res.set(http::field::content_type, type);
    res.set(http::field::cache_control, "private, max-age=3600");
    res.body() = std::move(body);
    return res;
}

json listEntry(const server::NoReadFrame& f) {
    return {{"id", f.id},
            {"camera", f.camera},
            {"sequence", f.sequence},
            {"capture_wall_ns", f.wall_ns},
            {"state", f.state},
            {"reason", f.why.reason},
            {"detail", f.why.detail},
            {"first_of_run", f.first_of_run},
            {"width", f.width},
            {"height", f.height},
            {"png_bytes", f.png.size()},
            {"thumbnail_bytes", f.thumbnail.size()}};
}

// Four finite [x, y] points of a detection's "corners", or none (a stored file may hold anything).
std::optional<std::vector<cv::Point>> corners(const json& d) {
    if (!d.is_object() || !d.contains("corners") || !d["corners"].is_array() || d["corners"].size() != 4)
        return std::nullopt;
    std::vector<cv::Point> out;
    for (const auto& p : d["corners"]) {
        if (!p.is_array() || p.size() != 2 || !p[0].is_number() || !p[1].is_number()) return std::nullopt;
        const double x = p[0].get<double>();
        const double y = p[1].get<double>();
        if (!std::isfinite(x) || !std::isfinite(y) || std::abs(x) > 1e5 || std::abs(y) > 1e5) return std::nullopt;
        out.emplace_back(static_cast<int>(std::lround(x)), static_cast<int>(std::lround(y)));
    }
    return out;
}

void outline(cv::Mat& image, const json& d, const cv::Scalar& color, int thickness, const std::string& label) {
    const auto pts = corners(d);
    if (!pts) return;
    cv::polylines(image, *pts, true, color, thickness, cv::LINE_AA);
    if (!label.empty())
        cv::putText(image, label, (*pts)[0] + cv::Point(2, -4), cv::FONT_HERSHEY_SIMPLEX, 0.5, color, 1, cv::LINE_AA);
}

std::string text(const json& j, const char* key) {
    return j.is_object() && j.contains(key) && j[key].is_string() ? j[key].get<std::string>() : "";
}

} // namespace

Expected<std::string> noReadOverlayPng(const server::NoReadFrame& f) {
    // The buffer's own PNG, decoded as every image is (core/common/image_decode.hpp).
    auto decoded =
        decodeImage(std::span(reinterpret_cast<const std::uint8_t*>(f.png.data()), f.png.size()), cv::IMREAD_GRAYSCALE);
    if (!decoded) return invalidArgument("no-read frame " + std::to_string(f.id) + ": its image does not decode");
    const cv::Mat gray = std::move(*decoded);
    cv::Mat image;
    cv::cvtColor(gray, image, cv::COLOR_GRAY2BGR);
    // The live view's colours (web/static/live.js), in BGR.
    const cv::Scalar pattern(255, 229, 0), dm(0, 212, 255), aruco(154, 61, 255);
    const json& r = f.result;
    if (r.contains("detections") && r["detections"].is_array()) {
        for (const auto& d : r["detections"]) {
            outline(image, d, pattern, 2, text(d, "payload"));
            if (d.is_object() && d.contains("sub_markers") && d["sub_markers"].is_object()) {
                for (const auto& [name, sub] : d["sub_markers"].items())
                    outline(image, sub, name.rfind("dm", 0) == 0 ? dm : aruco, 1, "");
            }
        }
    }
    if (r.contains("found") && r["found"].is_object()) {
        const json& found = r["found"];
        if (found.contains("arucos") && found["arucos"].is_array()) {
            for (const auto& a : found["arucos"])
                outline(image, a, aruco, 1,
                        a.is_object() && a.contains("id") && a["id"].is_number_integer()
                            ? "id " + std::to_string(a["id"].get<int>())
                            : "");
        }
        if (found.contains("data_matrices") && found["data_matrices"].is_array()) {
            for (const auto& d : found["data_matrices"])
                outline(image, d, dm, 1, text(d, "text").substr(0, 32));
        }
    }
    // The reason on a dark band across the top, readable on any image.
    const std::string caption = "camera " + std::to_string(f.camera) + ", frame " + std::to_string(f.sequence) + ": " +
                                f.why.reason + " - " + f.why.detail;
    const double scale = std::clamp(image.cols / 1600.0, 0.4, 1.2);
    const int band = static_cast<int>(28 * scale) + 6;
    cv::rectangle(image, cv::Rect(0, 0, image.cols, std::min(band, image.rows)), cv::Scalar(0, 0, 0), cv::FILLED);
    cv::putText(image, caption, cv::Point(6, band - 8), cv::FONT_HERSHEY_SIMPLEX, scale, cv::Scalar(255, 255, 255), 1,
                cv::LINE_AA);
    std::vector<unsigned char> png;
    cv::imencode(".png", image, png, {cv::IMWRITE_PNG_COMPRESSION, 3});
    return std::string(png.begin(), png.end());
}

void NoReadsApi::addRoutes(Router& r) {
    using V = http::verb;
    r.add(V::get, "/api/noreads", Access::Viewer, ctx_.handler(*this, &NoReadsApi::list));
    r.add(V::get, "/api/noreads/{file}", Access::Viewer, ctx_.handler(*this, &NoReadsApi::file));
    r.add(V::delete_, "/api/noreads", Access::Admin, ctx_.handler(*this, &NoReadsApi::clear));
}

// ?camera=K: that camera's frames, newest first, and the buffer's limits.
Response NoReadsApi::list(RequestContext& ctx) {
    const auto camera = ctx_.requestCamera(ctx);
    if (!camera) return ctx_.fromError(camera.error());
    json frames = json::array();
    json j{{"camera", *camera}, {"enabled", false}};
    if (buffer_ != nullptr) {
        for (const auto& f : buffer_->list(*camera))
            frames.push_back(listEntry(*f));
        const auto limits = buffer_->limits();
        const auto stats = buffer_->stats();
        j["enabled"] = limits.frames > 0;
        j["capacity"] = limits.frames;
        j["interval_ms"] = limits.interval.count();
        j["bytes"] = buffer_->bytes(*camera);
        j["max_bytes"] = limits.max_bytes;
        // Whether frames are also written to the recordings folder (never its path: docs/security.md).
        j["recorded"] = !limits.directory.empty();
        j["stats"] = {{"seen", stats.seen},           {"failures", stats.failures},
                      {"kept", stats.kept},           {"skipped_in_run", stats.skipped_in_run},
                      {"too_large", stats.too_large}, {"bus_dropped", stats.bus_dropped},
                      {"written", stats.written},     {"write_failures", stats.write_failures}};
    }
    j["frames"] = std::move(frames);
    return jsonResponse(j);
}

// <id>.png (?overlay=1: drawn on it; ?download=1: as an attachment), <id>.json, <id>.jpg.
Response NoReadsApi::file(RequestContext& ctx) {
    const auto name = parseFileName(ctx.param("file"));
    if (!name)
        return errorResponse(http::status::bad_request,
                             "a no-read image is named <id>.png, <id>.json or <id>.jpg (the id from GET /api/noreads)");
    const auto flag = [&](const char* key) -> std::optional<bool> {
        const std::string* v = ctx.queryValue(key);
        if (v == nullptr || *v == "0") return false;
        if (*v == "1") return true;
        return std::nullopt;
    };
    const auto overlay = flag("overlay");
    const auto download = flag("download");
    if (!overlay || !download) return errorResponse(http::status::bad_request, "overlay and download take 0 or 1");
    const server::NoReadPtr f = buffer_ != nullptr ? buffer_->find(name->id) : nullptr;
    if (!f)
        return errorResponse(http::status::not_found,
                             "no-read frame " + std::to_string(name->id) + " is not kept (any more)");
    const std::string stem = "noread-camera" + std::to_string(f->camera) + "-frame" + std::to_string(f->sequence) +
                             "-" + std::to_string(f->id);
    switch (name->part) {
    case Part::Json: {
        const std::string body = f->result.dump(2, ' ', false, json::error_handler_t::replace) + "\n";
        if (*download) return fileResponse(body, "application/json", stem + ".json");
        return jsonResponse(f->result);
    }
    case Part::Thumbnail:
        return imageResponse(f->thumbnail, "image/jpeg");
    case Part::Png:
        break;
    }
    std::string png = f->png;
    if (*overlay) {
        auto drawn = noReadOverlayPng(*f);
        if (!drawn) return ctx_.fromError(drawn.error());
        png = std::move(*drawn);
    }
    if (*download) return fileResponse(std::move(png), "image/png", stem + (*overlay ? "-overlay" : "") + ".png");
    return imageResponse(std::move(png), "image/png");
}

// ?camera=K: that camera's frames removed (and their files in the recordings folder).
Response NoReadsApi::clear(RequestContext& ctx) {
    const auto camera = ctx_.requestCamera(ctx);
    if (!camera) return ctx_.fromError(camera.error());
    const std::size_t removed = buffer_ != nullptr ? buffer_->clear(*camera) : 0;
    ctx_.audit(server::EventLevel::Info, "'" + ctx.principal->user + "' cleared the no-read images" +
                                             ctx_.cameraSuffix(*camera) + " (" + std::to_string(removed) + ")");
    return api::ok({{"ok", true}, {"removed", removed}});
}

} // namespace fima::web
