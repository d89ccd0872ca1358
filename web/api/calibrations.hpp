// Camera calibrations: listed, uploaded, downloaded, activated, deleted, each of one camera; and the calibration
// wizard's endpoints over CalibrationWizard, one wizard per camera (docs/http-api.md "Calibration"). Thread-safety:
// thread-safe; handlers run on the HTTP server's worker threads.
#pragma once

#include <memory>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "web/api/api_context.hpp"
#include "web/api/calibration_wizard.hpp"

namespace fima::web {

class CalibrationsApi {
  public:
    explicit CalibrationsApi(ApiContext& ctx);
    void addRoutes(Router& router);

  private:
    Response listCalibrations(RequestContext& ctx);
    Response uploadCalibration(RequestContext& ctx);
    Response downloadCalibration(RequestContext& ctx);
    Response activateCalibration(RequestContext& ctx);
    Response deleteCalibration(RequestContext& ctx);
    Response wizardState(RequestContext& ctx);
    Response wizardStart(RequestContext& ctx);
    Response wizardCapture(RequestContext& ctx);
    Response wizardUpload(RequestContext& ctx);
    Response wizardDeleteView(RequestContext& ctx);
    Response wizardThumbnail(RequestContext& ctx);
    Response wizardCompute(RequestContext& ctx);
    Response wizardAccept(RequestContext& ctx);
    Response wizardResult(RequestContext& ctx);

    // Adds a view to camera `camera`'s wizard: 201 with the state and "added", or 400 why not.
    [[nodiscard]] Response addWizardView(int camera, cv::Mat gray, std::string source);
    // Camera `camera`'s wizard (1..N, checked by the caller), and its state with "camera".
    [[nodiscard]] CalibrationWizard& wizard(int camera) const;
    [[nodiscard]] nlohmann::json wizardJson(int camera) const;

    ApiContext& ctx_;
    std::vector<std::unique_ptr<CalibrationWizard>> wizards_; // camera k's is wizards_[k - 1]
};

} // namespace fima::web
