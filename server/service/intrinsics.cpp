#include "server/service/intrinsics.hpp"

#include "core/calib/calibration.hpp"

namespace fima::server {
namespace {

std::string sizeText(cv::Size z) { return std::to_string(z.width) + "x" + std::to_string(z.height); }

void use(IntrinsicsChoice& choice, const calib::CameraCalibration& cal, const nlohmann::json& file) {
    pose::CameraIntrinsics intr;
    intr.matrix = cal.camera_matrix;
    intr.distortion = cal.distortion;
    choice.camera = intr;
    if (cal.image_size.area() > 0) choice.image_size = cal.image_size;
    choice.calibration_file = file;
}

} // namespace

IntrinsicsChoice chooseIntrinsics(const IntrinsicsSources& sources) {
    IntrinsicsChoice choice;
    if (sources.replay_calibration) {
        if (auto cal = calib::calibrationFromJson(*sources.replay_calibration)) {
            use(choice, *cal, *sources.replay_calibration);
        } else {
            choice.problem = "the replay's calibration.json is unusable: " + cal.error().message;
        }
        return choice;
    }
    if (sources.active) {
        const CalibrationRecord& record = *sources.active;
        auto cal = calib::parseCalibration(record.calibration.dump());
        if (!cal) {
            choice.problem = "the active calibration '" + record.name + "' is unusable: " + cal.error().message;
        } else if (sources.image_size && cal->image_size.area() > 0 && cal->image_size != *sources.image_size) {
            choice.mismatch = true;
            choice.problem = "the active calibration '" + record.name + "' was made for " + sizeText(cal->image_size) +
                             ", the camera delivers " + sizeText(*sources.image_size) +
                             ": no pose until a calibration for " + sizeText(*sources.image_size) + " is activated";
        } else {
            use(choice, *cal, record.calibration);
        }
        return choice;
    }
    if (sources.simulated) {
        const sim::CameraModel& model = *sources.simulated;
        pose::CameraIntrinsics intr;
        intr.matrix = model.matrix();
        choice.camera = intr;
        choice.image_size = cv::Size(model.width, model.height);
        choice.calibration_file = calib::calibrationJson(calib::calibrationOfModel(model));
        return choice;
    }
    choice.problem = "no active calibration: patterns are read without pose";
    return choice;
}

} // namespace fima::server
