#include "web/api/backup.hpp"

#include "server/store/settings.hpp"

namespace fima::web {
namespace {

using nlohmann::json;
using namespace api; // NOLINT(google-build-using-namespace): the shared request helpers

} // namespace

void BackupApi::addRoutes(Router& r) {
    using V = http::verb;
    r.add(V::get, "/api/config/backup", Access::Admin, ctx_.handler(*this, &BackupApi::backup));
    r.add(V::post, "/api/config/restore", Access::Admin, ctx_.handler(*this, &BackupApi::restore), kRestoreLimit);
}

Response BackupApi::backup(RequestContext& /*ctx*/) {
    auto doc = ctx_.backend().store->exportConfiguration();
    if (!doc) return ctx_.fromError(doc.error());
    return fileResponse(doc->dump(2) + "\n", "application/json", "fima-config.json");
}

Response BackupApi::restore(RequestContext& ctx) {
    auto body = ctx.json();
    if (!body) return ctx_.fromError(body.error());
    if (auto s = ctx_.backend().store->importConfiguration(*body); !s) return ctx_.fromError(s.error());
    ctx_.audit(server::EventLevel::Warning, "'" + ctx.principal->user + "' restored a configuration backup");
    // Every camera's values: camera 1's (the reader's keys with them, for every camera), then each
    // other camera's own keys.
    for (int camera = 1; static_cast<std::size_t>(camera) <= ctx_.cameras().size(); ++camera) {
        auto settings = ctx_.backend().store->settings(camera);
        if (!settings) continue;
        if (camera > 1) {
            std::erase_if(*settings, [](const auto& kv) {
                const server::SettingSpec* spec = server::findSetting(kv.first);
                return spec == nullptr || !spec->per_camera;
            });
        }
        ctx_.notifySettings(*settings, camera);
    }
    ctx_.notifyCalibration(0);
    return jsonResponse({{"ok", true}, {"applies", "restart"}});
}

} // namespace fima::web
