// A V4L2 camera (an infrared UVC or MIPI camera) as a FrameSource: memory-mapped streaming I/O,
// the pixel formats of pixel_format.hpp, resolution, frame rate, manual exposure and gain, and the
// buffer's own timestamp as the capture time. All system calls go through a V4l2Device, the seam
// the tests drive with a fake device. docs/camera-and-light.md lists the ioctls in order.
//
// Unplugging: any call answering ENODEV (or the like), or no usable frame for
// V4l2Options::no_frame_timeout while streaming, makes grab() return Lost. The owner then
// calls close() and, as often as it likes, open(): open() resolves the path again (a by-path name
// names the USB port, so the re-plugged camera is found whatever /dev/videoN it became) and
// re-applies every setting. Nothing needs a restart.
//
// Thread-safety: thread-bound (FrameSource). The light of `frame_sync_light` is called from the
// thread that calls grab().
#pragma once

#include <chrono>
#include <cstdint>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "server/camera/frame_source.hpp"
#include "server/camera/pixel_format.hpp"
#include "server/camera/v4l2_device.hpp"
#include "server/light/fill_light.hpp"

namespace fima::server {

struct V4l2Options {
    // An absolute device path ("/dev/video0", "/dev/v4l/by-path/...-video-index0") or a bare
    // by-path name ("pci-0000:00:14.0-usb-0:1:1.0-video-index0"), looked up in /dev/v4l/by-path.
    std::string device = "/dev/video0";
    // The formats to ask for, best first; the first one the device offers is used.
    std::vector<PixelFormat> formats{PixelFormat::Grey, PixelFormat::Y16, PixelFormat::Y10, PixelFormat::Yuyv,
                                     PixelFormat::Mjpeg};
    int width = 1280;
    int height = 720;
    double fps = 60;
    std::optional<double> exposure_us; // manual exposure (auto exposure is switched off); empty: left as is
    std::optional<double> gain;        // V4L2_CID_GAIN in the device's units; empty: left as is
    // V4L2_CID_GAIN in dB above the control's minimum (setting camera.gain_db): the control is
    // set to minimum + gain_db x gain_units_per_db. V4L2 gives gain no unit: the default (10, one
    // unit per 0.1 dB) is an assumption, to be checked against the camera's datasheet.
    // A device without a gain control opens all the same (gainControl() says so) and
    // apply() of a gain_db refuses with a message. Empty: left as is.
    std::optional<double> gain_db;
    double gain_units_per_db = 10;
    int buffers = 4; // mmap buffers asked for (the driver may give more)
    // A camera that streams and delivers no usable frame for this long (at least three frame
    // periods) is lost: grab() says Lost, and the owner reopens it as after an unplug. 0: never.
    std::chrono::milliseconds no_frame_timeout{3000};
    // Borrowed, may be null: told of each V4L2_EVENT_FRAME_SYNC, where the driver sends them.
    FillLight* frame_sync_light = nullptr;
};

// Errors: an empty device, a relative path, a size, rate, exposure, gain or buffer count out of
// range, no pixel format.
[[nodiscard]] Status validate(const V4l2Options& options);
// The path open() uses for `device` (a bare name is put under /dev/v4l/by-path).
[[nodiscard]] std::string resolveDevicePath(const std::string& device);

class V4l2Camera final : public FrameSource {
  public:
    struct Counters {
        std::uint64_t frames = 0;  // frames delivered
        std::uint64_t corrupt = 0; // buffers skipped: error flag, short, undecodable
        std::uint64_t dropped = 0; // gaps in the driver's sequence numbers
        std::uint64_t lost = 0;    // times the device went away or failed
        std::uint64_t frame_syncs = 0;
    };

    explicit V4l2Camera(V4l2Options options, std::unique_ptr<V4l2Device> device = nullptr);
    ~V4l2Camera() override;
    V4l2Camera(const V4l2Camera&) = delete;
    V4l2Camera& operator=(const V4l2Camera&) = delete;
    V4l2Camera(V4l2Camera&&) = delete;
    V4l2Camera& operator=(V4l2Camera&&) = delete;

    [[nodiscard]] std::string id() const override { return options_.device; }
    [[nodiscard]] Status open() override;
    void close() override;
    [[nodiscard]] bool isOpen() const override { return fd_ >= 0; }
    [[nodiscard]] GrabResult grab(std::chrono::milliseconds timeout) override;
    // Exposure and gain are set at once while streaming. A new size or rate restarts streaming on
    // the open device (STREAMOFF, buffers freed, S_FMT, S_PARM, new buffers, STREAMON); a size the
    // device answers differently, or a rate off by more than 2 %, is refused with a message and
    // the previous format streams again (if even that fails, the camera is closed: grab() says
    // Lost and the owner reopens it). While closed, the settings are kept for the next open().
    [[nodiscard]] Status apply(const CameraSettings& settings) override;
    [[nodiscard]] CameraSettings current() const override;

    [[nodiscard]] const Counters& counters() const { return counters_; }
    // The layout in use (valid while open).
    [[nodiscard]] const FrameLayout& layout() const { return layout_; }
    // Whether the driver accepted the frame-sync event subscription.
    [[nodiscard]] bool frameSyncEvents() const { return frame_sync_; }
    // Whether the device offers V4L2_CID_GAIN (known once open; true before).
    [[nodiscard]] bool gainControl() const { return gain_control_; }

  private:
    struct Buffer {
        void* data = nullptr;
        std::size_t length = 0;
    };
    Status openStreaming(const std::string& path);
    Status negotiateFormat(const std::string& path);
    Status setFrameRate();
    Status setControls();
    Status setControl(std::uint32_t id, const char* name, double value, double unit, double& actual);
    Status mapBuffers();
    void drainEvents();
    void stopStreaming();
    Status restartStreaming(bool check_size, bool check_fps);
    GrabResult lose(std::string what);
    // A grab that got no usable frame by its deadline: Timeout, or Lost once the camera has been
    // silent for no_frame_timeout; with what was skipped on the way.
    GrabResult noFrame(const SkippedFrames& skipped);

    V4l2Options options_;
    std::unique_ptr<V4l2Device> device_;
    int fd_ = -1;
    FrameLayout layout_;
    std::vector<Buffer> buffers_;
    bool frame_sync_ = false;
    bool gain_control_ = true;
    double actual_fps_ = 0;
    std::optional<double> actual_exposure_us_;
    std::optional<double> actual_gain_;
    std::optional<double> actual_gain_db_;
    std::optional<std::uint32_t> last_sequence_;
    SteadyClock::time_point last_frame_at_{}; // the last usable frame, or STREAMON
    std::uint64_t sequence_ = 0;
    Counters counters_;
};

} // namespace fima::server
