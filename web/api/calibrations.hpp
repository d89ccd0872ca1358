// Camera calibrations: listed, uploaded, downloaded, activated, deleted; and the calibration wizard's endpoints over
// CalibrationWizard (docs/http-api.md "Calibration"). Thread-safety: thread-safe; handlers run on the HTTP server's
// worker threads.
#pragma once

#include <string>

#include <opencv2/core.hpp>

#include "web/api/api_context.hpp"
#include "web/api/calibration_wizard.hpp"

namespace fima::web {

class CalibrationsApi {
  public:
    explicit CalibrationsApi(ApiContext& ctx) : ctx_(ctx) {}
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
    Response wizardCompute(RequestContext& ctx);
    Response wizardAccept(RequestContext& ctx);
    Response wizardResult(RequestContext& ctx);

    // Adds a view to the wizard: 201 with the state and "added", or 400 why not.
    [[nodiscard]] Response addWizardView(cv::Mat gray, std::string source);

    ApiContext& ctx_;
    CalibrationWizard wizard_;
};

} // namespace fima::web
