#include "server/camera/pixel_format.hpp"

#include <algorithm>
#include <array>
#include <cctype>

#include <linux/videodev2.h>
#include <opencv2/imgcodecs.hpp>

#include "core/common/image_decode.hpp"

namespace fima::server {
namespace {

struct FormatInfo {
    PixelFormat format;
    std::uint32_t code;
    std::string_view name;
    int bytes_per_pixel; // 0: compressed
};

constexpr std::array<FormatInfo, 5> kFormats{{
    {PixelFormat::Grey, V4L2_PIX_FMT_GREY, "GREY", 1},
    {PixelFormat::Y10, V4L2_PIX_FMT_Y10, "Y10", 2},
    {PixelFormat::Y16, V4L2_PIX_FMT_Y16, "Y16", 2},
    {PixelFormat::Yuyv, V4L2_PIX_FMT_YUYV, "YUYV", 2},
    {PixelFormat::Mjpeg, V4L2_PIX_FMT_MJPEG, "MJPEG", 0},
}};

const FormatInfo& info(PixelFormat f) {
    return *std::find_if(kFormats.begin(), kFormats.end(), [f](const FormatInfo& i) { return i.format == f; });
}

// 16-bit little-endian samples to 8 bits: the top 8 of `bits` significant bits.
cv::Mat from16(const FrameLayout& l, std::span<const std::uint8_t> data, int bits) {
    cv::Mat out(l.height, l.width, CV_8UC1);
    const int shift = bits - 8;
    const unsigned max = (1U << bits) - 1;
    for (int y = 0; y < l.height; ++y) {
        const std::uint8_t* src = data.data() + static_cast<std::size_t>(y) * l.bytes_per_line;
        auto* dst = out.ptr<std::uint8_t>(y);
        for (int x = 0; x < l.width; ++x) {
            const auto i = static_cast<std::size_t>(x) * 2;
            const unsigned v = std::min<unsigned>(max, src[i] | (static_cast<unsigned>(src[i + 1]) << 8));
            dst[x] = static_cast<std::uint8_t>(v >> shift);
        }
    }
    return out;
}

} // namespace

std::uint32_t fourcc(PixelFormat format) { return info(format).code; }

std::optional<PixelFormat> pixelFormatFromFourcc(std::uint32_t code) {
    for (const auto& i : kFormats) {
        if (i.code == code) return i.format;
    }
    return std::nullopt;
}

std::string fourccName(std::uint32_t code) {
    std::string s(4, '?');
    for (int i = 0; i < 4; ++i) {
        const auto c = static_cast<unsigned char>((code >> (8 * i)) & 0xFFU);
        if (std::isprint(c) != 0) s[static_cast<std::size_t>(i)] = static_cast<char>(c);
    }
    return s;
}

std::optional<PixelFormat> parsePixelFormat(std::string_view name) {
    std::string upper(name);
    std::transform(upper.begin(), upper.end(), upper.begin(),
                   [](unsigned char c) { return static_cast<char>(std::toupper(c)); });
    if (upper == "MJPG") return PixelFormat::Mjpeg;
    for (const auto& i : kFormats) {
        if (upper == i.name) return i.format;
    }
    return std::nullopt;
}

std::string_view pixelFormatName(PixelFormat format) { return info(format).name; }

Status validateLayout(const FrameLayout& l) {
    constexpr int kMaxSide = 16384;
    if (l.width < 1 || l.height < 1 || l.width > kMaxSide || l.height > kMaxSide) {
        return invalidArgument("frame size " + std::to_string(l.width) + "x" + std::to_string(l.height) +
                               " is out of range");
    }
    const int bpp = info(l.format).bytes_per_pixel;
    if (bpp > 0 && l.bytes_per_line < static_cast<std::size_t>(l.width) * static_cast<std::size_t>(bpp)) {
        return invalidArgument("a line of " + std::to_string(l.bytes_per_line) + " bytes cannot hold " +
                               std::to_string(l.width) + " " + std::string(info(l.format).name) + " pixels");
    }
    return Done{};
}

Expected<cv::Mat> toGray(const FrameLayout& l, std::span<const std::uint8_t> data) {
    if (auto valid = validateLayout(l); !valid) return valid.error();
    const int bpp = info(l.format).bytes_per_pixel;
    if (bpp > 0) {
        const std::size_t needed =
            l.bytes_per_line * static_cast<std::size_t>(l.height - 1) + static_cast<std::size_t>(l.width * bpp);
        if (data.size() < needed) {
            return invalidArgument("frame of " + std::to_string(data.size()) + " bytes is shorter than the " +
                                   std::to_string(needed) + " its " + std::string(info(l.format).name) +
                                   " layout needs");
        }
    }
    switch (l.format) {
    case PixelFormat::Grey: {
        // A view over the device's lines, then a packed copy of its own.
        const cv::Mat view(l.height, l.width, CV_8UC1, const_cast<std::uint8_t*>(data.data()), l.bytes_per_line);
        return view.clone();
    }
    case PixelFormat::Y10:
        return from16(l, data, 10);
    case PixelFormat::Y16:
        return from16(l, data, 16);
    case PixelFormat::Yuyv: {
        cv::Mat out(l.height, l.width, CV_8UC1);
        for (int y = 0; y < l.height; ++y) {
            const std::uint8_t* src = data.data() + static_cast<std::size_t>(y) * l.bytes_per_line;
            auto* dst = out.ptr<std::uint8_t>(y);
            for (int x = 0; x < l.width; ++x)
                dst[x] = src[static_cast<std::size_t>(x) * 2];
        }
        return out;
    }
    case PixelFormat::Mjpeg: {
        if (data.size() < 4 || data[0] != 0xFF || data[1] != 0xD8) return invalidArgument("frame is not a JPEG");
        // At most the size the device said (a corrupt header must not allocate more).
        ImageLimits limits;
        limits.max_side = std::max(l.width, l.height);
        limits.max_pixels = static_cast<std::int64_t>(l.width) * l.height;
        auto image = decodeImage(data, cv::IMREAD_GRAYSCALE, limits);
        if (!image) return invalidArgument("JPEG frame does not decode: " + image.error().message);
        cv::Mat decoded = std::move(*image);
        if (decoded.cols != l.width || decoded.rows != l.height) {
            return invalidArgument("JPEG frame is " + std::to_string(decoded.cols) + "x" +
                                   std::to_string(decoded.rows) + ", the device said " + std::to_string(l.width) + "x" +
                                   std::to_string(l.height));
        }
        return decoded;
    }
    }
    return Error{Error::Code::Internal, "unknown pixel format"};
}

} // namespace fima::server
