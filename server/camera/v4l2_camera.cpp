#include "server/camera/v4l2_camera.hpp"

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <system_error>

#include <linux/videodev2.h>
#include <poll.h>

namespace fima::server {
namespace {

constexpr int kMaxSide = 16384;
constexpr double kMaxFps = 1000;
constexpr double kMaxExposureUs = 10e6;
constexpr double kMaxGainDb = 48; // the setting camera.gain_db's range
constexpr int kMaxBuffers = 32;
constexpr double kExposureUnitUs = 100; // V4L2_CID_EXPOSURE_ABSOLUTE counts 100 µs

std::string errnoText(int negative_errno) { return std::generic_category().message(-negative_errno); }

// errno values that mean the device itself is gone (unplugged, driver unbound).
bool deviceGone(int negative_errno) {
    return negative_errno == -ENODEV || negative_errno == -ENXIO || negative_errno == -ENOENT ||
           negative_errno == -EPIPE || negative_errno == -EBADF;
}

Error openError(const std::string& path, int r) {
    if (r == -ENOENT || r == -ENODEV || r == -ENXIO) {
        return ioError("no camera at " + path + " (unplugged, or a wrong path: see ls -l /dev/v4l/by-path)");
    }
    if (r == -EACCES || r == -EPERM) {
        return ioError("permission denied opening " + path +
                       ": the service user needs the 'video' group (docs/camera-and-light.md)");
    }
    if (r == -EBUSY) return ioError(path + " is in use by another program");
    return ioError("cannot open " + path + ": " + errnoText(r));
}

SteadyClock::time_point fromTimeval(const timeval& tv) {
    return SteadyClock::time_point(std::chrono::duration_cast<SteadyClock::duration>(
        std::chrono::seconds(tv.tv_sec) + std::chrono::microseconds(tv.tv_usec)));
}

} // namespace

std::string resolveDevicePath(const std::string& device) {
    if (!device.empty() && device.front() == '/') return device;
    return "/dev/v4l/by-path/" + device;
}

Status validate(const V4l2Options& o) {
    if (o.device.empty()) return invalidArgument("camera device is empty");
    if (o.device.front() != '/' && o.device.find('/') != std::string::npos) {
        return invalidArgument("camera device '" + o.device + "' must be an absolute path or a /dev/v4l/by-path name");
    }
    if (o.width < 1 || o.height < 1 || o.width > kMaxSide || o.height > kMaxSide) {
        return invalidArgument("camera size " + std::to_string(o.width) + "x" + std::to_string(o.height) +
                               " is out of range (1.." + std::to_string(kMaxSide) + ")");
    }
    if (!(std::isfinite(o.fps) && o.fps > 0 && o.fps <= kMaxFps)) {
        return invalidArgument("camera frame rate must be in (0, 1000] fps");
    }
    if (o.exposure_us && !(std::isfinite(*o.exposure_us) && *o.exposure_us > 0 && *o.exposure_us <= kMaxExposureUs)) {
        return invalidArgument("camera exposure must be in (0, 10 000 000] µs");
    }
    if (o.gain && !(std::isfinite(*o.gain) && *o.gain >= 0)) return invalidArgument("camera gain must be >= 0");
    if (o.gain_db && !(std::isfinite(*o.gain_db) && *o.gain_db >= 0 && *o.gain_db <= kMaxGainDb)) {
        return invalidArgument("camera gain must be in 0..48 dB");
    }
    if (!(std::isfinite(o.gain_units_per_db) && o.gain_units_per_db > 0)) {
        return invalidArgument("camera gain units per dB must be > 0");
    }
    if (o.buffers < 2 || o.buffers > kMaxBuffers) return invalidArgument("camera buffers must be in 2..32");
    if (o.formats.empty()) return invalidArgument("no pixel format to ask the camera for");
    if (o.no_frame_timeout < std::chrono::milliseconds::zero())
        return invalidArgument("camera no-frame timeout must be >= 0");
    return Done{};
}

V4l2Camera::V4l2Camera(V4l2Options options, std::unique_ptr<V4l2Device> device)
    : options_(std::move(options)), device_(device ? std::move(device) : std::make_unique<SystemV4l2Device>()) {}

V4l2Camera::~V4l2Camera() { close(); }

Status V4l2Camera::open() {
    if (isOpen()) return Done{};
    if (auto valid = validate(options_); !valid) return valid.error();
    const std::string path = resolveDevicePath(options_.device);
    const int fd = device_->open(path);
    if (fd < 0) return openError(path, fd);
    fd_ = fd;
    if (auto s = openStreaming(path); !s) {
        close();
        return s.error();
    }
    return Done{};
}

// QUERYCAP -> ENUM_FMT + S_FMT -> S_PARM -> controls -> REQBUFS, QUERYBUF + mmap, QBUF -> STREAMON.
Status V4l2Camera::openStreaming(const std::string& path) {
    v4l2_capability cap{};
    if (const int r = device_->ioctl(fd_, VIDIOC_QUERYCAP, &cap); r < 0) {
        return ioError(path + " is not a V4L2 device (VIDIOC_QUERYCAP: " + errnoText(r) + ")");
    }
    const std::uint32_t caps = (cap.capabilities & V4L2_CAP_DEVICE_CAPS) != 0 ? cap.device_caps : cap.capabilities;
    if ((caps & V4L2_CAP_VIDEO_CAPTURE) == 0) {
        return invalidArgument(path + " cannot capture video (a metadata node? try the by-path name ending in "
                                      "video-index0)");
    }
    if ((caps & V4L2_CAP_STREAMING) == 0) return invalidArgument(path + " does not support streaming I/O");
    if (auto s = negotiateFormat(path); !s) return s;
    if (auto s = setFrameRate(); !s) return Error{s.error().code, path + ": " + s.error().message};
    if (auto s = setControls(); !s) return Error{s.error().code, path + ": " + s.error().message};
    if (auto s = mapBuffers(); !s) return Error{s.error().code, path + ": " + s.error().message};

    frame_sync_ = false;
    if (options_.frame_sync_light != nullptr) {
        v4l2_event_subscription sub{};
        sub.type = V4L2_EVENT_FRAME_SYNC;
        frame_sync_ = device_->ioctl(fd_, VIDIOC_SUBSCRIBE_EVENT, &sub) == 0;
    }
    int type = V4L2_BUF_TYPE_VIDEO_CAPTURE;
    if (const int r = device_->ioctl(fd_, VIDIOC_STREAMON, &type); r < 0) {
        return ioError(path + ": VIDIOC_STREAMON: " + errnoText(r));
    }
    last_sequence_.reset();
    last_frame_at_ = SteadyClock::now();
    return Done{};
}

Status V4l2Camera::negotiateFormat(const std::string& path) {
    std::vector<std::uint32_t> offered;
    for (std::uint32_t i = 0; i < 256; ++i) {
        v4l2_fmtdesc desc{};
        desc.index = i;
        desc.type = V4L2_BUF_TYPE_VIDEO_CAPTURE;
        if (device_->ioctl(fd_, VIDIOC_ENUM_FMT, &desc) < 0) break;
        offered.push_back(desc.pixelformat);
    }
    std::optional<PixelFormat> chosen;
    for (PixelFormat f : options_.formats) {
        if (std::find(offered.begin(), offered.end(), fourcc(f)) != offered.end()) {
            chosen = f;
            break;
        }
    }
    if (!chosen) {
        std::string list;
        for (std::uint32_t code : offered)
            list += (list.empty() ? "" : ", ") + fourccName(code);
        return invalidArgument(path + " offers none of the pixel formats asked for (it offers: " +
                               (list.empty() ? "nothing" : list) + ")");
    }
    v4l2_format fmt{};
    fmt.type = V4L2_BUF_TYPE_VIDEO_CAPTURE;
    fmt.fmt.pix.width = static_cast<std::uint32_t>(options_.width);
    fmt.fmt.pix.height = static_cast<std::uint32_t>(options_.height);
    fmt.fmt.pix.pixelformat = fourcc(*chosen);
    fmt.fmt.pix.field = V4L2_FIELD_NONE;
    if (const int r = device_->ioctl(fd_, VIDIOC_S_FMT, &fmt); r < 0) {
        return ioError(path + ": VIDIOC_S_FMT " + std::string(pixelFormatName(*chosen)) + " " +
                       std::to_string(options_.width) + "x" + std::to_string(options_.height) + ": " + errnoText(r));
    }
    // The driver may have changed what was asked: believe its answer, but check it.
    if (fmt.fmt.pix.pixelformat != fourcc(*chosen)) {
        return invalidArgument(path + " answered VIDIOC_S_FMT with format " + fourccName(fmt.fmt.pix.pixelformat) +
                               " instead of " + std::string(pixelFormatName(*chosen)));
    }
    if (fmt.fmt.pix.width > kMaxSide || fmt.fmt.pix.height > kMaxSide) {
        return invalidArgument(path + " answered VIDIOC_S_FMT with an impossible size");
    }
    layout_.format = *chosen;
    layout_.width = static_cast<int>(fmt.fmt.pix.width);
    layout_.height = static_cast<int>(fmt.fmt.pix.height);
    layout_.bytes_per_line = *chosen == PixelFormat::Mjpeg ? 0 : fmt.fmt.pix.bytesperline;
    if (auto valid = validateLayout(layout_); !valid) {
        return invalidArgument(path + " answered VIDIOC_S_FMT with a bad layout: " + valid.error().message);
    }
    return Done{};
}

Status V4l2Camera::setFrameRate() {
    v4l2_streamparm parm{};
    parm.type = V4L2_BUF_TYPE_VIDEO_CAPTURE;
    if (device_->ioctl(fd_, VIDIOC_G_PARM, &parm) < 0 || (parm.parm.capture.capability & V4L2_CAP_TIMEPERFRAME) == 0) {
        actual_fps_ = 0; // the device runs at its own rate and does not say it
        return Done{};
    }
    parm.parm.capture.timeperframe.numerator = 1000;
    parm.parm.capture.timeperframe.denominator = static_cast<std::uint32_t>(std::lround(options_.fps * 1000));
    if (const int r = device_->ioctl(fd_, VIDIOC_S_PARM, &parm); r < 0) {
        return ioError("VIDIOC_S_PARM " + std::to_string(options_.fps) + " fps: " + errnoText(r));
    }
    const auto& tpf = parm.parm.capture.timeperframe;
    if (tpf.numerator == 0 || tpf.denominator == 0) return invalidArgument("the device answered a frame period of 0");
    actual_fps_ = static_cast<double>(tpf.denominator) / tpf.numerator;
    return Done{};
}

Status V4l2Camera::setControl(std::uint32_t id, const char* name, double value, double unit, double& actual) {
    v4l2_queryctrl q{};
    q.id = id;
    if (device_->ioctl(fd_, VIDIOC_QUERYCTRL, &q) < 0 || (q.flags & V4L2_CTRL_FLAG_DISABLED) != 0) {
        return invalidArgument(std::string("the camera has no ") + name + " control");
    }
    const double wanted = value / unit;
    if (wanted < q.minimum - 0.5 || wanted > q.maximum + 0.5) {
        return invalidArgument(std::string(name) + " " + std::to_string(value) + " is outside the camera's range [" +
                               std::to_string(q.minimum * unit) + ", " + std::to_string(q.maximum * unit) + "]");
    }
    const std::int64_t step = std::max(1, q.step);
    std::int64_t v = q.minimum + std::llround((wanted - q.minimum) / static_cast<double>(step)) * step;
    v = std::clamp<std::int64_t>(v, q.minimum, q.maximum);
    v4l2_control c{id, static_cast<std::int32_t>(v)};
    if (const int r = device_->ioctl(fd_, VIDIOC_S_CTRL, &c); r < 0) {
        return ioError(std::string("setting ") + name + ": " + errnoText(r));
    }
    v4l2_control back{id, 0};
    actual = (device_->ioctl(fd_, VIDIOC_G_CTRL, &back) == 0 ? back.value : c.value) * unit;
    return Done{};
}

Status V4l2Camera::setControls() {
    if (options_.exposure_us) {
        // Manual exposure first: the absolute exposure is inactive while auto exposure runs.
        v4l2_queryctrl q{};
        q.id = V4L2_CID_EXPOSURE_AUTO;
        if (device_->ioctl(fd_, VIDIOC_QUERYCTRL, &q) == 0 && (q.flags & V4L2_CTRL_FLAG_DISABLED) == 0) {
            v4l2_control c{V4L2_CID_EXPOSURE_AUTO, V4L2_EXPOSURE_MANUAL};
            if (const int r = device_->ioctl(fd_, VIDIOC_S_CTRL, &c); r < 0) {
                return ioError("switching auto exposure off: " + errnoText(r));
            }
        }
        double actual = 0;
        if (auto s =
                setControl(V4L2_CID_EXPOSURE_ABSOLUTE, "exposure (µs)", *options_.exposure_us, kExposureUnitUs, actual);
            !s) {
            return s;
        }
        actual_exposure_us_ = actual;
    }
    if (options_.gain) {
        double actual = 0;
        if (auto s = setControl(V4L2_CID_GAIN, "gain", *options_.gain, 1.0, actual); !s) return s;
        actual_gain_ = actual;
    }
    if (options_.gain_db) {
        // In dB above the control's minimum; a device without the control is no error here
        // (apply() refuses a gain it cannot set, open() must not fail on it).
        v4l2_queryctrl q{};
        q.id = V4L2_CID_GAIN;
        gain_control_ = device_->ioctl(fd_, VIDIOC_QUERYCTRL, &q) == 0 && (q.flags & V4L2_CTRL_FLAG_DISABLED) == 0;
        if (gain_control_) {
            const double unit = 1.0 / options_.gain_units_per_db;
            double actual = 0;
            if (auto s = setControl(V4L2_CID_GAIN, "gain (dB)", q.minimum * unit + *options_.gain_db, unit, actual); !s)
                return s;
            actual_gain_db_ = actual - q.minimum * unit;
        } else {
            actual_gain_db_.reset();
        }
    }
    return Done{};
}

Status V4l2Camera::mapBuffers() {
    v4l2_requestbuffers req{};
    req.count = static_cast<std::uint32_t>(options_.buffers);
    req.type = V4L2_BUF_TYPE_VIDEO_CAPTURE;
    req.memory = V4L2_MEMORY_MMAP;
    if (const int r = device_->ioctl(fd_, VIDIOC_REQBUFS, &req); r < 0) {
        return ioError("VIDIOC_REQBUFS (memory-mapped streaming): " + errnoText(r));
    }
    if (req.count < 2 || req.count > kMaxBuffers) {
        return ioError("the device gave " + std::to_string(req.count) + " buffers (2..32 needed)");
    }
    const std::size_t min_length =
        layout_.bytes_per_line * static_cast<std::size_t>(layout_.height); // 0 for MJPEG: any length
    for (std::uint32_t i = 0; i < req.count; ++i) {
        v4l2_buffer b{};
        b.type = V4L2_BUF_TYPE_VIDEO_CAPTURE;
        b.memory = V4L2_MEMORY_MMAP;
        b.index = i;
        if (const int r = device_->ioctl(fd_, VIDIOC_QUERYBUF, &b); r < 0) {
            return ioError("VIDIOC_QUERYBUF " + std::to_string(i) + ": " + errnoText(r));
        }
        if (b.length == 0 || b.length < min_length) {
            return ioError("buffer " + std::to_string(i) + " holds " + std::to_string(b.length) +
                           " bytes, less than a frame");
        }
        Buffer buf{nullptr, b.length};
        if (const int r = device_->mmap(fd_, b.length, b.m.offset, &buf.data); r < 0) {
            return ioError("mmap of buffer " + std::to_string(i) + ": " + errnoText(r));
        }
        buffers_.push_back(buf);
        if (const int r = device_->ioctl(fd_, VIDIOC_QBUF, &b); r < 0) {
            return ioError("VIDIOC_QBUF " + std::to_string(i) + ": " + errnoText(r));
        }
    }
    return Done{};
}

void V4l2Camera::stopStreaming() {
    // On an unplugged device these fail with ENODEV; the memory is released anyway.
    int type = V4L2_BUF_TYPE_VIDEO_CAPTURE;
    (void)device_->ioctl(fd_, VIDIOC_STREAMOFF, &type);
    for (const Buffer& b : buffers_)
        device_->munmap(b.data, b.length);
    buffers_.clear();
    v4l2_requestbuffers req{};
    req.type = V4L2_BUF_TYPE_VIDEO_CAPTURE;
    req.memory = V4L2_MEMORY_MMAP;
    (void)device_->ioctl(fd_, VIDIOC_REQBUFS, &req);
}

// STREAMOFF, buffers freed -> S_FMT -> S_PARM -> REQBUFS, mmap, QBUF -> STREAMON, on the open
// descriptor (the controls and the event subscription stay as they are).
Status V4l2Camera::restartStreaming(bool check_size, bool check_fps) {
    const std::string path = resolveDevicePath(options_.device);
    stopStreaming();
    if (auto s = negotiateFormat(path); !s) return s;
    if (check_size && (layout_.width != options_.width || layout_.height != options_.height)) {
        return invalidArgument(path + " cannot capture " + std::to_string(options_.width) + "x" +
                               std::to_string(options_.height) + " (it answered " + std::to_string(layout_.width) +
                               "x" + std::to_string(layout_.height) + ")");
    }
    if (auto s = setFrameRate(); !s) return Error{s.error().code, path + ": " + s.error().message};
    if (check_fps && actual_fps_ > 0 && std::abs(actual_fps_ - options_.fps) > std::max(0.5, 0.02 * options_.fps)) {
        return invalidArgument(path + " cannot capture " + describeFormat(layout_.width, layout_.height, options_.fps) +
                               " (it answered " + describeFormat(layout_.width, layout_.height, actual_fps_) + ")");
    }
    if (auto s = mapBuffers(); !s) return Error{s.error().code, path + ": " + s.error().message};
    int type = V4L2_BUF_TYPE_VIDEO_CAPTURE;
    if (const int r = device_->ioctl(fd_, VIDIOC_STREAMON, &type); r < 0) {
        return ioError(path + ": VIDIOC_STREAMON: " + errnoText(r));
    }
    last_sequence_.reset();
    last_frame_at_ = SteadyClock::now();
    return Done{};
}

void V4l2Camera::close() {
    if (fd_ < 0) return;
    stopStreaming();
    device_->close(fd_);
    fd_ = -1;
    frame_sync_ = false;
}

GrabResult V4l2Camera::lose(std::string what) {
    ++counters_.lost;
    GrabResult r;
    r.status = GrabStatus::Lost;
    r.error = resolveDevicePath(options_.device) + ": " + std::move(what);
    return r;
}

void V4l2Camera::drainEvents() {
    for (int i = 0; i < 64; ++i) {
        v4l2_event ev{};
        if (device_->ioctl(fd_, VIDIOC_DQEVENT, &ev) < 0) return;
        if (ev.type == V4L2_EVENT_FRAME_SYNC && options_.frame_sync_light != nullptr) {
            ++counters_.frame_syncs;
            options_.frame_sync_light->onExposureStart();
        }
    }
}

GrabResult V4l2Camera::noFrame(const SkippedFrames& skipped) {
    using namespace std::chrono;
    const auto limit = std::max(
        duration_cast<SteadyClock::duration>(options_.no_frame_timeout),
        duration_cast<SteadyClock::duration>(duration<double>(3 / (actual_fps_ > 0 ? actual_fps_ : options_.fps))));
    const auto silent = SteadyClock::now() - last_frame_at_;
    if (options_.no_frame_timeout > milliseconds::zero() && silent > limit) {
        const auto tenths = duration_cast<milliseconds>(silent).count() / 100;
        GrabResult r = lose("no usable frame for " + std::to_string(tenths / 10) + "." + std::to_string(tenths % 10) +
                            " s (" + (skipped.count == 0 ? "the driver delivers none" : skipped.describe()) + ")");
        r.skipped = skipped.count;
        return r;
    }
    GrabResult r;
    r.status = GrabStatus::Timeout;
    r.error = skipped.describe();
    r.skipped = skipped.count;
    return r;
}

GrabResult V4l2Camera::grab(std::chrono::milliseconds timeout) {
    if (!isOpen()) return lose("camera is not open");
    const auto deadline = SteadyClock::now() + timeout;
    SkippedFrames skipped; // buffers skipped on the way, and why
    for (;;) {
        const auto left = std::chrono::duration_cast<std::chrono::milliseconds>(deadline - SteadyClock::now());
        const int events =
            device_->poll(fd_, POLLIN | POLLPRI, static_cast<int>(std::max<std::int64_t>(0, left.count())));
        if (events < 0) return lose("poll: " + errnoText(events));
        if (events == 0) return noFrame(skipped);
        if ((events & POLLPRI) != 0) drainEvents();
        if ((events & (POLLIN | POLLERR | POLLHUP)) == 0) continue;

        v4l2_buffer b{};
        b.type = V4L2_BUF_TYPE_VIDEO_CAPTURE;
        b.memory = V4L2_MEMORY_MMAP;
        const int r = device_->ioctl(fd_, VIDIOC_DQBUF, &b);
        if (r == -EAGAIN) {
            if ((events & (POLLERR | POLLHUP)) != 0) return lose("the device reports an error (POLLERR)");
            continue;
        }
        if (r < 0)
            return lose(deviceGone(r) ? "the device went away (" + errnoText(r) + ")"
                                      : "VIDIOC_DQBUF: " + errnoText(r));
        if (b.index >= buffers_.size())
            return lose("the driver returned buffer " + std::to_string(b.index) + " of " +
                        std::to_string(buffers_.size()));
        const Buffer& buf = buffers_[b.index];
        std::size_t used = b.bytesused;
        if (used == 0 && layout_.format != PixelFormat::Mjpeg) used = buf.length; // some drivers leave it 0
        Expected<cv::Mat> gray = [&]() -> Expected<cv::Mat> {
            if ((b.flags & V4L2_BUF_FLAG_ERROR) != 0) return ioError("the driver flagged the buffer as corrupt");
            if (used > buf.length) {
                return ioError("the driver says it filled " + std::to_string(used) + " bytes of a " +
                               std::to_string(buf.length) + "-byte buffer");
            }
            return toGray(layout_, {static_cast<const std::uint8_t*>(buf.data), used});
        }();
        const std::string bad = gray ? std::string() : gray.error().message;
        const auto arrival = SteadyClock::now();
        if (const int q = device_->ioctl(fd_, VIDIOC_QBUF, &b); q < 0) {
            return lose(deviceGone(q) ? "the device went away (" + errnoText(q) + ")" : "VIDIOC_QBUF: " + errnoText(q));
        }
        if (last_sequence_ && b.sequence > *last_sequence_ + 1) counters_.dropped += b.sequence - *last_sequence_ - 1;
        last_sequence_ = b.sequence;
        if (!bad.empty()) {
            ++counters_.corrupt;
            skipped.add("skipped frame " + std::to_string(b.sequence) + ": " + bad);
            // A driver that only sends corrupt buffers does not keep grab() past its deadline.
            if (SteadyClock::now() >= deadline) return noFrame(skipped);
            continue;
        }

        GrabResult out;
        out.status = GrabStatus::Ok;
        out.error = skipped.describe();
        out.skipped = skipped.count;
        last_frame_at_ = arrival;
        Frame& f = out.frame;
        f.source_id = options_.device;
        f.source_sequence = sequence_++;
        f.gray = std::move(gray.value());
        // The buffer's timestamp, where it is on the monotonic clock (steady_clock on Linux);
        // taken at the start of exposure (SOE) or at the end of the frame (EOF, then moved back by
        // the exposure time), else the arrival time.
        const bool monotonic = (b.flags & V4L2_BUF_FLAG_TIMESTAMP_MASK) == V4L2_BUF_FLAG_TIMESTAMP_MONOTONIC;
        const bool soe = (b.flags & V4L2_BUF_FLAG_TSTAMP_SRC_MASK) == V4L2_BUF_FLAG_TSTAMP_SRC_SOE;
        std::string source = "arrival";
        f.capture_time = arrival;
        if (monotonic && (b.timestamp.tv_sec != 0 || b.timestamp.tv_usec != 0)) {
            f.capture_time = fromTimeval(b.timestamp);
            source = soe ? "start_of_exposure" : "end_of_frame";
            if (!soe && actual_exposure_us_) {
                f.capture_time -= std::chrono::microseconds(std::llround(*actual_exposure_us_));
                source = "end_of_frame_minus_exposure";
            }
            if (f.capture_time > arrival) { // a driver clock that is not ours after all
                f.capture_time = arrival;
                source = "arrival";
            }
        }
        const auto age = std::chrono::duration_cast<std::chrono::nanoseconds>(arrival - f.capture_time);
        f.wall_time_ns = std::chrono::duration_cast<std::chrono::nanoseconds>(
                             std::chrono::system_clock::now().time_since_epoch() - age)
                             .count();
        f.metadata = {{"pixel_format", std::string(pixelFormatName(layout_.format))},
                      {"timestamp_source", source},
                      {"driver_sequence", b.sequence}};
        if (actual_exposure_us_) f.metadata["exposure_us"] = *actual_exposure_us_;
        if (actual_gain_) f.metadata["gain"] = *actual_gain_;
        if (actual_gain_db_) f.metadata["gain_db"] = *actual_gain_db_;
        ++counters_.frames;
        return out;
    }
}

Status V4l2Camera::apply(const CameraSettings& s) {
    V4l2Options next = options_;
    if (s.width) next.width = *s.width;
    if (s.height) next.height = *s.height;
    if (s.fps) next.fps = *s.fps;
    if (s.exposure_us) next.exposure_us = *s.exposure_us;
    if (s.gain) next.gain = *s.gain;
    if (s.gain_db) next.gain_db = *s.gain_db;
    if (auto valid = validate(next); !valid) return valid.error();
    const bool resize = next.width != options_.width || next.height != options_.height;
    const bool rate = next.fps != options_.fps;
    const V4l2Options previous = options_;
    options_ = next;
    if (!isOpen()) return Done{};
    if (resize || rate) {
        // A format the device does not take exactly is refused: the previous one streams again.
        if (auto st = restartStreaming(resize, rate); !st) {
            options_ = previous;
            if (auto back = restartStreaming(false, false); !back) {
                close(); // the owner opens it again, as after an unplug
                return Error{st.error().code, st.error().message + "; the previous format did not restart either (" +
                                                  back.error().message + "): the camera is reopened"};
            }
            return st;
        }
    }
    if (auto st = setControls(); !st) {
        options_.exposure_us = previous.exposure_us;
        options_.gain = previous.gain;
        options_.gain_db = previous.gain_db;
        return st;
    }
    if (s.gain_db && !gain_control_) {
        return invalidArgument(options_.device +
                               " has no gain control (V4L2_CID_GAIN): the gain is kept for a camera that has one");
    }
    return Done{};
}

CameraSettings V4l2Camera::current() const {
    CameraSettings s;
    if (isOpen()) {
        s.width = layout_.width;
        s.height = layout_.height;
        if (actual_fps_ > 0) s.fps = actual_fps_;
    }
    s.exposure_us = actual_exposure_us_;
    s.gain = actual_gain_;
    s.gain_db = actual_gain_db_;
    return s;
}

} // namespace fima::server
