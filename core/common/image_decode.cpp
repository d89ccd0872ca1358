#include "core/common/image_decode.hpp"

#include <algorithm>
#include <array>
#include <cctype>
#include <fstream>
#include <limits>
#include <string_view>
#include <vector>

#include <opencv2/imgcodecs.hpp>

namespace fima {
namespace {

using Bytes = std::span<const std::uint8_t>;

std::uint32_t be(Bytes b, std::size_t at, std::size_t n) {
    std::uint32_t v = 0;
    for (std::size_t i = 0; i < n; ++i)
        v = (v << 8) | b[at + i];
    return v;
}

std::uint32_t le(Bytes b, std::size_t at, std::size_t n) {
    std::uint32_t v = 0;
    for (std::size_t i = n; i-- > 0;)
        v = (v << 8) | b[at + i];
    return v;
}

bool startsWith(Bytes b, std::string_view prefix) {
    return b.size() >= prefix.size() && std::equal(prefix.begin(), prefix.end(), b.begin(), [](char c, std::uint8_t x) {
               return static_cast<std::uint8_t>(c) == x;
           });
}

Error cutShort(const char* format) { return invalidArgument(std::string(format) + " image: the header is cut short"); }

Expected<ImageHeader> sized(const char* format, std::uint64_t width, std::uint64_t height) {
    if (width == 0 || height == 0) return invalidArgument(std::string(format) + " image: it declares a size of 0");
    // Clamped so that any declared size fits an int; the limits refuse it anyway.
    constexpr std::uint64_t kCap = 1U << 30;
    return ImageHeader{format, static_cast<int>(std::min(width, kCap)), static_cast<int>(std::min(height, kCap))};
}

Expected<ImageHeader> png(Bytes b) {
    // Signature, then the IHDR chunk first: length, "IHDR", width, height (big-endian).
    if (b.size() < 24) return cutShort("PNG");
    if (!startsWith(b.subspan(12), "IHDR")) return invalidArgument("PNG image: IHDR is not the first chunk");
    return sized("PNG", be(b, 16, 4), be(b, 20, 4));
}

Expected<ImageHeader> jpeg(Bytes b) {
    // The markers in order up to the first frame header (SOF0..SOF15 but DHT, JPG and DAC).
    std::size_t at = 2;
    while (true) {
        while (at < b.size() && b[at] != 0xFF)
            ++at; // libjpeg skips garbage between markers too
        while (at < b.size() && b[at] == 0xFF)
            ++at; // fill bytes
        if (at >= b.size()) return cutShort("JPEG");
        const std::uint8_t marker = b[at++];
        if (marker == 0x01 || (marker >= 0xD0 && marker <= 0xD8)) continue; // no length
        if (marker == 0xD9 || marker == 0xDA) return invalidArgument("JPEG image: no frame header before the scan");
        if (at + 2 > b.size()) return cutShort("JPEG");
        const std::size_t length = be(b, at, 2);
        if (length < 2) return invalidArgument("JPEG image: a marker segment is shorter than its length field");
        const bool frame = marker >= 0xC0 && marker <= 0xCF && marker != 0xC4 && marker != 0xC8 && marker != 0xCC;
        if (frame) {
            if (length < 7 || at + 7 > b.size()) return cutShort("JPEG");
            return sized("JPEG", be(b, at + 5, 2), be(b, at + 3, 2)); // precision, height, width
        }
        at += length;
    }
}

Expected<ImageHeader> bmp(Bytes b) {
    if (b.size() < 18) return cutShort("BMP");
    const std::uint32_t dib = le(b, 14, 4);
    if (dib == 12) { // OS/2 core header: 16-bit sizes
        if (b.size() < 22) return cutShort("BMP");
        return sized("BMP", le(b, 18, 2), le(b, 20, 2));
    }
    if (b.size() < 26) return cutShort("BMP");
    const auto width = static_cast<std::int32_t>(le(b, 18, 4));
    const auto height = static_cast<std::int32_t>(le(b, 22, 4)); // negative: top-down rows
    const auto magnitude = [](std::int32_t v) {
        return v < 0 ? -static_cast<std::uint64_t>(v) : static_cast<std::uint64_t>(v);
    };
    return sized("BMP", magnitude(width), magnitude(height));
}

// PAM (P7), read line by line as OpenCV 4.6's PAM reader reads it: after "P7" and a line break,
// each line is blank, a comment ('#' first), or an identifier of up to 8 characters (ENDHDR,
// HEIGHT, WIDTH, DEPTH, MAXVAL or TUPLTYPE; any other is refused) and its value, the rest of the
// line (the whitespace before it skipped, line breaks too; at most 255 characters; trailing
// whitespace dropped), until ENDHDR. A number is decimal digits and nothing after them, each
// given once; a TUPLTYPE one of the five OpenCV knows. Only what OpenCV 4.6 decodes right as
// grey is taken: DEPTH 1 (grey) or DEPTH 3 (RGB), MAXVAL 2-65535, without a TUPLTYPE or with the
// one of that DEPTH (GRAYSCALE, RGB). Its DEPTH 2 (grey and alpha) decoded as grey writes a row
// and a half a row, past the image's end (a heap overflow, seen under valgrind); DEPTH 4 decodes
// a quarter of each row; MAXVAL 1 reads one-byte samples as packed bits; a TUPLTYPE against
// DEPTH garbles the image or reads past its row.
Expected<ImageHeader> pam(Bytes b) {
    constexpr std::size_t kScan = 4096;
    const std::size_t end = std::min(b.size(), kScan);
    const auto bad = [](const std::string& why) { return invalidArgument("PAM image: " + why); };
    const auto space = [](std::uint8_t c) { return std::isspace(c) != 0; };
    const auto lineBreak = [](std::uint8_t c) { return c == '\n' || c == '\r'; };
    if (!lineBreak(b[2])) return bad("no line break after P7");
    std::size_t at = 3;
    std::optional<long> width, height, depth, maxval;
    std::string tupltype;
    const auto number = [](const std::string& value, std::optional<long>& field) -> bool {
        if (field || value.empty() || value.size() > 10) return false; // given twice: OpenCV refuses it
        long v = 0;
        for (const char c : value) {
            if (c < '0' || c > '9') return false;
            v = v * 10 + (c - '0');
        }
        if (v >= std::numeric_limits<int>::max()) return false;
        field = v;
        return true;
    };
    for (;;) {
        while (at < end && space(b[at]))
            ++at;
        if (at >= end) return cutShort("PAM");
        if (b[at] == '#') {
            while (at < end && !lineBreak(b[at]))
                ++at;
            ++at;
            continue;
        }
        std::string ident;
        while (at < end && !space(b[at]) && ident.size() < 8)
            ident.push_back(static_cast<char>(b[at++]));
        if (at >= end) return cutShort("PAM");
        if (!space(b[at])) return bad("a header identifier longer than 8 characters");
        std::string value;
        if (!lineBreak(b[at])) {
            while (at < end && space(b[at]))
                ++at;
            while (at < end && !lineBreak(b[at]) && value.size() < 255)
                value.push_back(static_cast<char>(b[at++]));
            if (at >= end) return cutShort("PAM");
            if (!lineBreak(b[at])) return bad("a header value longer than 255 characters");
            while (!value.empty() && space(static_cast<std::uint8_t>(value.back())))
                value.pop_back();
        }
        ++at; // the line break
        if (ident == "ENDHDR") break;
        bool ok = true;
        if (ident == "WIDTH") {
            ok = number(value, width);
        } else if (ident == "HEIGHT") {
            ok = number(value, height);
        } else if (ident == "DEPTH") {
            ok = number(value, depth);
        } else if (ident == "MAXVAL") {
            ok = number(value, maxval);
        } else if (ident == "TUPLTYPE") {
            constexpr std::array<std::string_view, 5> kKnown{"BLACKANDWHITE", "GRAYSCALE", "GRAYSCALE_ALPHA", "RGB",
                                                             "RGB_ALPHA"};
            if (std::find(kKnown.begin(), kKnown.end(), value) == kKnown.end()) return bad("an unknown TUPLTYPE");
            tupltype = value;
        } else {
            return bad("an unknown header field");
        }
        if (!ok) return bad("a header number that is not one, out of range, or given twice");
    }
    if (!width || !height || !depth || !maxval) return bad("the header lacks WIDTH, HEIGHT, DEPTH or MAXVAL");
    if (*maxval < 2 || *maxval > 65535) return bad("MAXVAL outside 2-65535 (one-bit samples are refused)");
    // Without a TUPLTYPE OpenCV infers one only for 8-bit samples.
    const bool grey = *depth == 1 && (tupltype == "GRAYSCALE" || (tupltype.empty() && *maxval < 256));
    const bool rgb = *depth == 3 && (tupltype == "RGB" || (tupltype.empty() && *maxval < 256));
    if (!grey && !rgb) return bad("only DEPTH 1 (GRAYSCALE) and DEPTH 3 (RGB) images are taken");
    return sized("PAM", static_cast<std::uint64_t>(*width), static_cast<std::uint64_t>(*height));
}

// PBM/PGM/PPM (P1..P6): whitespace- and comment-separated width and height after the magic;
// PAM (P7): see pam().
Expected<ImageHeader> pnm(Bytes b) {
    if (b[1] == '7') return pam(b);
    constexpr std::size_t kScan = 4096; // OpenCV's own header reads stop long before this
    std::size_t at = 2;
    const std::size_t end = std::min(b.size(), kScan);
    const auto number = [](const std::string& t) -> std::optional<std::uint64_t> {
        if (t.empty() || t.size() > 12) return std::nullopt;
        std::uint64_t v = 0;
        for (const char c : t) {
            if (c < '0' || c > '9') return std::nullopt;
            v = v * 10 + static_cast<std::uint64_t>(c - '0');
        }
        return v;
    };
    // As OpenCV's PxM reader reads them: comments and whitespace before a number, its digits,
    // and the one byte after them taken with it (so a '#' right after a number starts no
    // comment: "65535#65535" is a width and a height to OpenCV, not a width and a comment).
    const auto readNumber = [&]() -> std::optional<std::uint64_t> {
        while (at < end && (b[at] == '#' || std::isspace(b[at]) != 0)) {
            if (b[at] == '#') {
                while (at < end && b[at] != '\n' && b[at] != '\r')
                    ++at;
            }
            ++at;
        }
        std::string digits;
        while (at < end && std::isdigit(b[at]) != 0 && digits.size() < 13)
            digits.push_back(static_cast<char>(b[at++]));
        ++at; // the byte that ended it
        return number(digits);
    };
    const auto w = readNumber();
    const auto h = readNumber();
    if (!w || !h) return invalidArgument("PNM image: the header has no width and height");
    return sized("PNM", *w, *h);
}

Expected<ImageHeader> tiff(Bytes b) {
    // The first image file directory's ImageWidth (256) and ImageLength (257) tags.
    const bool little = b[0] == 'I';
    const auto read = [&](std::size_t at, std::size_t n) { return little ? le(b, at, n) : be(b, at, n); };
    if (b.size() < 8) return cutShort("TIFF");
    const std::size_t ifd = read(4, 4);
    if (ifd > b.size() || b.size() - ifd < 2) return cutShort("TIFF");
    const std::size_t entries = read(ifd, 2);
    std::optional<std::uint64_t> w, h;
    for (std::size_t i = 0; i < entries; ++i) {
        const std::size_t e = ifd + 2 + 12 * i;
        if (e + 12 > b.size()) break;
        const std::uint32_t tag = read(e, 2), type = read(e + 2, 2);
        if (tag != 256 && tag != 257) continue;
        std::uint64_t v = 0;
        if (type == 3) {
            v = read(e + 8, 2); // SHORT
        } else if (type == 4) {
            v = read(e + 8, 4); // LONG
        } else {
            return invalidArgument("TIFF image: its size is neither a SHORT nor a LONG");
        }
        (tag == 256 ? w : h) = v;
    }
    if (!w || !h) return invalidArgument("TIFF image: the first directory has no width and height");
    return sized("TIFF", *w, *h);
}

Expected<ImageHeader> webp(Bytes b) {
    if (b.size() < 30) return cutShort("WebP");
    const Bytes chunk = b.subspan(12, 4), data = b.subspan(20);
    if (startsWith(chunk, "VP8 ")) { // lossy: a key frame's 14-bit sizes after its start code
        if (data[3] != 0x9D || data[4] != 0x01 || data[5] != 0x2A)
            return invalidArgument("WebP image: no VP8 start code");
        return sized("WebP", le(data, 6, 2) & 0x3FFFU, le(data, 8, 2) & 0x3FFFU);
    }
    if (startsWith(chunk, "VP8L")) { // lossless: 14 bits each of width - 1 and height - 1
        if (data[0] != 0x2F) return invalidArgument("WebP image: no VP8L signature");
        const std::uint32_t bits = le(data, 1, 4);
        return sized("WebP", (bits & 0x3FFFU) + 1, ((bits >> 14) & 0x3FFFU) + 1);
    }
    if (startsWith(chunk, "VP8X")) // extended: the canvas, 24 bits each of width - 1 and height - 1
        return sized("WebP", le(data, 4, 3) + 1ULL, le(data, 7, 3) + 1ULL);
    return invalidArgument("WebP image: an unknown first chunk");
}

} // namespace

Expected<ImageHeader> readImageHeader(Bytes bytes) {
    if (bytes.empty()) return invalidArgument("empty: not an image");
    if (startsWith(bytes, "\x89PNG\r\n\x1a\n")) return png(bytes);
    if (startsWith(bytes, "\xFF\xD8\xFF")) return jpeg(bytes);
    if (startsWith(bytes, "BM")) return bmp(bytes);
    if (bytes.size() >= 3 && bytes[0] == 'P' && bytes[1] >= '1' && bytes[1] <= '7' && std::isspace(bytes[2]) != 0)
        return pnm(bytes);
    if (startsWith(bytes, std::string_view("II*\0", 4)) || startsWith(bytes, std::string_view("MM\0*", 4)))
        return tiff(bytes);
    if (startsWith(bytes, "RIFF") && bytes.size() >= 12 && startsWith(bytes.subspan(8), "WEBP")) return webp(bytes);
    return invalidArgument("not a PNG, JPEG, BMP, PNM, TIFF or WebP image");
}

Expected<cv::Mat> decodeImage(Bytes bytes, int flags, const ImageLimits& limits) {
    auto header = readImageHeader(bytes);
    if (!header) return header.error();
    const auto size = std::to_string(header->width) + " x " + std::to_string(header->height);
    if (header->width > limits.max_side || header->height > limits.max_side ||
        static_cast<std::int64_t>(header->width) * header->height > limits.max_pixels) {
        return invalidArgument(std::string(header->format) + " image of " + size + " pixels: larger than the " +
                               std::to_string(limits.max_pixels) + " pixels (" + std::to_string(limits.max_side) +
                               " a side) taken");
    }
    cv::Mat image;
    try {
        // imdecode takes a Mat header over the bytes; it only reads them.
        const cv::Mat view(1, static_cast<int>(bytes.size()), CV_8UC1, const_cast<std::uint8_t*>(bytes.data()));
        image = cv::imdecode(view, flags);
    } catch (const cv::Exception& e) {
        // e.err, not e.msg: the message would name OpenCV's source file and line.
        return invalidArgument(std::string(header->format) + " image does not decode: " + e.err);
    }
    if (image.empty()) return invalidArgument(std::string(header->format) + " image does not decode (corrupt)");
    return image;
}

Expected<cv::Mat> readImageFile(const std::string& path, int flags, const ImageLimits& limits,
                                std::size_t max_file_bytes) {
    std::ifstream in(path, std::ios::binary | std::ios::ate);
    if (!in) return ioError(path + ": cannot open");
    const auto length = static_cast<std::streamoff>(in.tellg());
    if (length < 0) return ioError(path + ": cannot read");
    if (static_cast<std::size_t>(length) > max_file_bytes) {
        return invalidArgument(path + ": " + std::to_string(length) + " bytes, larger than the " +
                               std::to_string(max_file_bytes) + " an image may have");
    }
    std::vector<std::uint8_t> bytes(static_cast<std::size_t>(length));
    in.seekg(0);
    if (!in.read(reinterpret_cast<char*>(bytes.data()), length)) return ioError(path + ": cannot read");
    auto image = decodeImage(bytes, flags, limits);
    if (!image) return Error{image.error().code, path + ": " + image.error().message};
    return image;
}

} // namespace fima
