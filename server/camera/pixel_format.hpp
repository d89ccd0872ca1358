// The pixel formats an infrared camera delivers over V4L2, and their conversion to the 8-bit grey
// frame the detector reads. Every size is checked against the buffer before a byte is read.
// Thread-safety: pure functions; reentrant.
#pragma once

#include <cstddef>
#include <cstdint>
#include <optional>
#include <span>
#include <string>
#include <string_view>

#include <opencv2/core.hpp>

#include "core/common/expected.hpp"

namespace fima::server {

enum class PixelFormat {
    Grey,  // V4L2_PIX_FMT_GREY: 8-bit luminance
    Y10,   // V4L2_PIX_FMT_Y10: 10 bits in the low bits of a little-endian 16-bit word
    Y16,   // V4L2_PIX_FMT_Y16: 16-bit little-endian luminance
    Yuyv,  // V4L2_PIX_FMT_YUYV: 4:2:2, Y0 U Y1 V; the Y bytes are kept
    Mjpeg, // V4L2_PIX_FMT_MJPEG: one JPEG per frame
};

// The V4L2 fourcc of `format`, and back (nullopt: not one of ours).
[[nodiscard]] std::uint32_t fourcc(PixelFormat format);
[[nodiscard]] std::optional<PixelFormat> pixelFormatFromFourcc(std::uint32_t code);
// "GREY", "Y10 ", "YUYV", ...: any fourcc as its four characters (unprintable bytes as '?').
[[nodiscard]] std::string fourccName(std::uint32_t code);
// Parses a settings value: "GREY", "Y10", "Y16", "YUYV", "MJPEG" (or "MJPG"), any case.
[[nodiscard]] std::optional<PixelFormat> parsePixelFormat(std::string_view name);
[[nodiscard]] std::string_view pixelFormatName(PixelFormat format);

// The layout the device reported for its frames (VIDIOC_G_FMT).
struct FrameLayout {
    PixelFormat format = PixelFormat::Grey;
    int width = 0;
    int height = 0;
    std::size_t bytes_per_line = 0; // 0 for compressed formats
};

// Errors: a width or height that is not positive, a line shorter than the pixels it must hold.
[[nodiscard]] Status validateLayout(const FrameLayout& layout);

// One frame's bytes (`data`: what the driver says it filled) as CV_8UC1 of layout.width x
// layout.height (a new buffer; `data` may be reused at once). Errors: a buffer too short for the
// layout, a JPEG that does not decode or whose size is not the layout's.
[[nodiscard]] Expected<cv::Mat> toGray(const FrameLayout& layout, std::span<const std::uint8_t> data);

} // namespace fima::server
