// A V4L2 device in memory for the camera's tests: the ioctls V4l2Camera makes, with formats,
// controls, timestamps, frames on demand, corrupt buffers, and unplugging and re-plugging.
// The test keeps the shared FakeV4l2State to steer the device after the camera owns it.
#pragma once

#include <chrono>
#include <cstdint>
#include <cstring>
#include <functional>
#include <map>
#include <memory>
#include <string>
#include <vector>

#include <cerrno>
#include <linux/videodev2.h>
#include <poll.h>

#include "server/camera/v4l2_device.hpp"

namespace fima::server::testing {

struct FakeControl {
    std::int32_t minimum = 0;
    std::int32_t maximum = 0;
    std::int32_t step = 1;
    std::int32_t value = 0;
};

struct FakeV4l2State {
    std::string path = "/dev/video0";
    bool present = true;
    std::uint32_t capabilities = V4L2_CAP_VIDEO_CAPTURE | V4L2_CAP_STREAMING;
    std::vector<std::uint32_t> formats{V4L2_PIX_FMT_YUYV, V4L2_PIX_FMT_GREY};
    std::uint32_t max_width = 1280, max_height = 720;
    std::uint32_t line_padding = 0; // extra bytes at the end of each line
    bool timeperframe = true;
    std::uint32_t fps_limit = 30; // the device's fastest rate
    std::map<std::uint32_t, FakeControl> controls{
        {V4L2_CID_EXPOSURE_AUTO, {0, 3, 1, V4L2_EXPOSURE_APERTURE_PRIORITY}},
        {V4L2_CID_EXPOSURE_ABSOLUTE, {1, 5000, 1, 100}},
        {V4L2_CID_GAIN, {0, 100, 1, 10}},
    };
    std::uint32_t timestamp_flags = V4L2_BUF_FLAG_TIMESTAMP_MONOTONIC | V4L2_BUF_FLAG_TSTAMP_SRC_SOE;
    std::chrono::microseconds timestamp_age{3000}; // how long before the DQBUF the frame's timestamp lies
    bool frame_sync_events = false;
    int pending_frames = 0; // frames the "sensor" has ready
    int corrupt_next = 0;   // so many next buffers carry V4L2_BUF_FLAG_ERROR
    std::uint32_t sequence_step = 1;
    // Writes a frame into the buffer and returns bytesused; default: a ramp of the format.
    std::function<std::size_t(std::uint8_t*, std::size_t, std::uint32_t)> fill;

    // Observed.
    std::uint32_t width = 0, height = 0, pixelformat = 0, bytesperline = 0;
    std::uint32_t fps = 0;
    bool streaming = false;
    int opens = 0;
    int open_fds = 0;
    std::size_t mapped = 0;
    std::vector<std::string> calls;
    std::vector<std::chrono::steady_clock::time_point> timestamps; // of delivered buffers
    int pending_events = 0;
};

class FakeV4l2Device final : public V4l2Device {
  public:
    explicit FakeV4l2Device(std::shared_ptr<FakeV4l2State> state) : s_(std::move(state)) {}

    int open(const std::string& path) override {
        s_->calls.emplace_back("open");
        if (!s_->present || path != s_->path) return -ENOENT;
        ++s_->opens;
        ++s_->open_fds;
        return 7;
    }
    void close(int /*fd*/) override {
        s_->calls.emplace_back("close");
        --s_->open_fds;
        s_->streaming = false;
    }
    int mmap(int /*fd*/, std::size_t length, std::int64_t offset, void** address) override {
        if (!s_->present) return -ENODEV;
        const auto i = static_cast<std::size_t>(offset / kOffsetStep);
        if (i >= buffers_.size() || length != buffers_[i].data.size()) return -EINVAL;
        *address = buffers_[i].data.data();
        ++s_->mapped;
        return 0;
    }
    void munmap(void* /*address*/, std::size_t /*length*/) override { --s_->mapped; }
    int poll(int /*fd*/, short events, int /*timeout_ms*/) override {
        if (!s_->present) return POLLERR;
        int r = 0;
        if ((events & POLLPRI) != 0 && s_->pending_events > 0) r |= POLLPRI;
        if (s_->streaming && s_->pending_frames > 0 && queuedCount() > 0) r |= POLLIN;
        return r;
    }
    int ioctl(int /*fd*/, unsigned long request, void* arg) override;

  private:
    static constexpr std::int64_t kOffsetStep = 1 << 20;
    struct Buffer {
        std::vector<std::uint8_t> data;
        bool queued = false;
    };
    [[nodiscard]] int queuedCount() const {
        int n = 0;
        for (const auto& b : buffers_)
            n += b.queued ? 1 : 0;
        return n;
    }
    [[nodiscard]] std::size_t frameBytes() const {
        if (s_->pixelformat == V4L2_PIX_FMT_MJPEG) return static_cast<std::size_t>(s_->width) * s_->height;
        return static_cast<std::size_t>(s_->bytesperline) * s_->height;
    }
    std::size_t defaultFill(std::uint8_t* p, std::size_t length, std::uint32_t seq) const;

    std::shared_ptr<FakeV4l2State> s_;
    std::vector<Buffer> buffers_;
    std::uint32_t sequence_ = 0;
};

inline std::size_t FakeV4l2Device::defaultFill(std::uint8_t* p, std::size_t length, std::uint32_t seq) const {
    std::memset(p, 0, length);
    for (std::uint32_t y = 0; y < s_->height; ++y) {
        std::uint8_t* line = p + static_cast<std::size_t>(y) * s_->bytesperline;
        for (std::uint32_t x = 0; x < s_->width; ++x) {
            const auto v = static_cast<std::uint8_t>((x + y + seq) & 0xFFU);
            const std::size_t i = static_cast<std::size_t>(x) * 2;
            switch (s_->pixelformat) {
            case V4L2_PIX_FMT_GREY:
                line[x] = v;
                break;
            case V4L2_PIX_FMT_YUYV:
                line[i] = v;
                line[i + 1] = 128;
                break;
            default: // Y16: the 8-bit value in the top byte
                line[i] = 0;
                line[i + 1] = v;
                break;
            }
        }
    }
    return frameBytes();
}

inline int FakeV4l2Device::ioctl(int /*fd*/, unsigned long request, void* arg) {
    if (!s_->present) return -ENODEV;
    switch (request) {
    case VIDIOC_QUERYCAP: {
        s_->calls.emplace_back("QUERYCAP");
        auto* cap = static_cast<v4l2_capability*>(arg);
        *cap = {};
        cap->capabilities = s_->capabilities | V4L2_CAP_DEVICE_CAPS;
        cap->device_caps = s_->capabilities;
        return 0;
    }
    case VIDIOC_ENUM_FMT: {
        auto* d = static_cast<v4l2_fmtdesc*>(arg);
        if (d->index >= s_->formats.size()) return -EINVAL;
        d->pixelformat = s_->formats[d->index];
        return 0;
    }
    case VIDIOC_S_FMT: {
        s_->calls.emplace_back("S_FMT");
        if (s_->streaming) return -EBUSY;
        auto& pix = static_cast<v4l2_format*>(arg)->fmt.pix;
        bool known = false;
        for (auto f : s_->formats)
            known = known || f == pix.pixelformat;
        if (!known) pix.pixelformat = s_->formats.front(); // as drivers do: their own choice
        pix.width = std::min(pix.width, s_->max_width);
        pix.height = std::min(pix.height, s_->max_height);
        const std::uint32_t bpp = pix.pixelformat == V4L2_PIX_FMT_GREY ? 1 : 2;
        pix.bytesperline = pix.pixelformat == V4L2_PIX_FMT_MJPEG ? 0 : pix.width * bpp + s_->line_padding;
        s_->width = pix.width;
        s_->height = pix.height;
        s_->pixelformat = pix.pixelformat;
        s_->bytesperline = pix.bytesperline;
        return 0;
    }
    case VIDIOC_G_PARM: {
        auto* p = static_cast<v4l2_streamparm*>(arg);
        p->parm.capture.capability = s_->timeperframe ? V4L2_CAP_TIMEPERFRAME : 0;
        p->parm.capture.timeperframe = {1, s_->fps == 0 ? s_->fps_limit : s_->fps};
        return 0;
    }
    case VIDIOC_S_PARM: {
        s_->calls.emplace_back("S_PARM");
        auto& t = static_cast<v4l2_streamparm*>(arg)->parm.capture.timeperframe;
        if (t.numerator == 0) return -EINVAL;
        s_->fps = std::min(s_->fps_limit, std::max<std::uint32_t>(1, t.denominator / t.numerator));
        t = {1, s_->fps};
        return 0;
    }
    case VIDIOC_QUERYCTRL: {
        auto* q = static_cast<v4l2_queryctrl*>(arg);
        const auto it = s_->controls.find(q->id);
        if (it == s_->controls.end()) return -EINVAL;
        q->minimum = it->second.minimum;
        q->maximum = it->second.maximum;
        q->step = it->second.step;
        q->flags = 0;
        return 0;
    }
    case VIDIOC_S_CTRL:
    case VIDIOC_G_CTRL: {
        auto* c = static_cast<v4l2_control*>(arg);
        const auto it = s_->controls.find(c->id);
        if (it == s_->controls.end()) return -EINVAL;
        if (request == VIDIOC_G_CTRL) {
            c->value = it->second.value;
            return 0;
        }
        s_->calls.emplace_back("S_CTRL " + std::to_string(c->id - V4L2_CID_BASE) + "=" + std::to_string(c->value));
        if (c->value < it->second.minimum || c->value > it->second.maximum) return -ERANGE;
        it->second.value = c->value;
        return 0;
    }
    case VIDIOC_REQBUFS: {
        auto* r = static_cast<v4l2_requestbuffers*>(arg);
        s_->calls.emplace_back("REQBUFS " + std::to_string(r->count));
        if (r->memory != V4L2_MEMORY_MMAP) return -EINVAL;
        buffers_.assign(r->count, Buffer{std::vector<std::uint8_t>(frameBytes()), false});
        return 0;
    }
    case VIDIOC_QUERYBUF: {
        auto* b = static_cast<v4l2_buffer*>(arg);
        if (b->index >= buffers_.size()) return -EINVAL;
        b->length = static_cast<std::uint32_t>(buffers_[b->index].data.size());
        b->m.offset = static_cast<std::uint32_t>(b->index * kOffsetStep);
        return 0;
    }
    case VIDIOC_QBUF: {
        auto* b = static_cast<v4l2_buffer*>(arg);
        if (b->index >= buffers_.size() || buffers_[b->index].queued) return -EINVAL;
        buffers_[b->index].queued = true;
        return 0;
    }
    case VIDIOC_DQBUF: {
        auto* b = static_cast<v4l2_buffer*>(arg);
        if (!s_->streaming || s_->pending_frames == 0) return -EAGAIN;
        for (std::uint32_t i = 0; i < buffers_.size(); ++i) {
            if (!buffers_[i].queued) continue;
            buffers_[i].queued = false;
            --s_->pending_frames;
            auto& data = buffers_[i].data;
            const std::size_t used = s_->fill ? s_->fill(data.data(), data.size(), sequence_)
                                              : defaultFill(data.data(), data.size(), sequence_);
            b->index = i;
            b->bytesused = static_cast<std::uint32_t>(used);
            b->length = static_cast<std::uint32_t>(data.size());
            b->flags = s_->timestamp_flags;
            if (s_->corrupt_next > 0) {
                --s_->corrupt_next;
                b->flags |= V4L2_BUF_FLAG_ERROR;
            }
            b->sequence = sequence_;
            sequence_ += s_->sequence_step;
            const auto t = std::chrono::steady_clock::now() - s_->timestamp_age;
            const auto us = std::chrono::duration_cast<std::chrono::microseconds>(t.time_since_epoch()).count();
            b->timestamp.tv_sec = us / 1000000;
            b->timestamp.tv_usec = us % 1000000;
            s_->timestamps.emplace_back(std::chrono::microseconds(us));
            return 0;
        }
        return -EAGAIN;
    }
    case VIDIOC_STREAMON:
        s_->calls.emplace_back("STREAMON");
        s_->streaming = true;
        return 0;
    case VIDIOC_STREAMOFF:
        s_->calls.emplace_back("STREAMOFF");
        s_->streaming = false;
        for (auto& b : buffers_)
            b.queued = false;
        return 0;
    case VIDIOC_SUBSCRIBE_EVENT:
        s_->calls.emplace_back("SUBSCRIBE_EVENT");
        return s_->frame_sync_events ? 0 : -EINVAL;
    case VIDIOC_DQEVENT: {
        if (s_->pending_events == 0) return -ENOENT;
        --s_->pending_events;
        auto* e = static_cast<v4l2_event*>(arg);
        *e = {};
        e->type = V4L2_EVENT_FRAME_SYNC;
        return 0;
    }
    default:
        return -ENOTTY;
    }
}

} // namespace fima::server::testing
