// fima::decodeImage: the size an image's header declares is checked before OpenCV decodes it
// (OpenCV's own limit lets a 236-byte JPEG declaring 32000 x 32000 pixels take 1 GB and half a
// minute); each format's header read right; anything else refused with a message.
#include <gtest/gtest.h>

#include <cstdint>
#include <string>
#include <utility>
#include <vector>

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "core/common/image_decode.hpp"
#include "tests/support/image_bytes.hpp"
#include "tests/support/strings.hpp"
#include "tests/support/temp_dir.hpp"

namespace {

using Bytes = std::vector<std::uint8_t>;
using fima::testing::declaredJpeg;

Bytes encode(const std::string& ext, const cv::Mat& image, const std::vector<int>& params = {}) {
    Bytes out;
    EXPECT_TRUE(cv::imencode(ext, image, out, params)) << ext;
    return out;
}

cv::Mat pattern(int width, int height) {
    cv::Mat m(height, width, CV_8UC1);
    for (int y = 0; y < height; ++y)
        for (int x = 0; x < width; ++x)
            m.at<std::uint8_t>(y, x) = static_cast<std::uint8_t>((x * 7 + y * 13) & 0xFF);
    return m;
}

using fima::testing::contains;

} // namespace

TEST(ImageDecode, ATinyJpegDeclaringAHugeImageIsRefusedBeforeDecoding) {
    const Bytes jpeg = declaredJpeg(32000, 32000);
    ASSERT_LT(jpeg.size(), 300U);
    const auto header = fima::readImageHeader(jpeg);
    ASSERT_TRUE(header) << header.error().message;
    EXPECT_EQ(header->width, 32000);
    EXPECT_EQ(header->height, 32000);
    const auto image = fima::decodeImage(jpeg, cv::IMREAD_GRAYSCALE);
    ASSERT_FALSE(image);
    EXPECT_TRUE(contains(image.error().message, "32000 x 32000")) << image.error().message;
    EXPECT_TRUE(contains(image.error().message, "larger than")) << image.error().message;
    // The same file within the limits decodes (the check refuses by size, not by the content).
    const auto small = fima::decodeImage(declaredJpeg(64, 48), cv::IMREAD_GRAYSCALE);
    ASSERT_TRUE(small) << small.error().message;
    EXPECT_EQ(small->size(), cv::Size(64, 48));
}

TEST(ImageDecode, TheLimitsAreThePixelCountAndTheSide) {
    const Bytes png = encode(".png", pattern(100, 50));
    fima::ImageLimits limits;
    limits.max_pixels = 5000;
    EXPECT_TRUE(fima::decodeImage(png, cv::IMREAD_GRAYSCALE, limits));
    limits.max_pixels = 4999;
    EXPECT_FALSE(fima::decodeImage(png, cv::IMREAD_GRAYSCALE, limits));
    limits.max_pixels = 5000;
    limits.max_side = 99;
    EXPECT_FALSE(fima::decodeImage(png, cv::IMREAD_GRAYSCALE, limits));
    // A PNG declaring 2^31 - 1 a side (the largest PNG allows) is refused, not overflowed.
    Bytes huge = png;
    for (int i = 16; i < 24; ++i)
        huge[static_cast<std::size_t>(i)] = i == 16 || i == 20 ? 0x7F : 0xFF;
    const auto refused = fima::decodeImage(huge, cv::IMREAD_GRAYSCALE);
    ASSERT_FALSE(refused);
    EXPECT_TRUE(contains(refused.error().message, "larger than")) << refused.error().message;
}

TEST(ImageDecode, EachFormatsHeaderGivesItsSizeAndTheImageDecodes) {
    const cv::Mat grey = pattern(37, 23);
    cv::Mat colour;
    cv::cvtColor(grey, colour, cv::COLOR_GRAY2BGR);
    cv::Mat deep;
    grey.convertTo(deep, CV_16U, 256);
    struct Case {
        std::string ext;
        cv::Mat image;
        std::vector<int> params;
        std::string format;
    };
    const std::vector<Case> cases{
        {".png", grey, {}, "PNG"},     {".png", deep, {}, "PNG"},
        {".jpg", colour, {}, "JPEG"},  {".jpg", grey, {cv::IMWRITE_JPEG_PROGRESSIVE, 1}, "JPEG"},
        {".bmp", grey, {}, "BMP"},     {".bmp", colour, {}, "BMP"},
        {".pgm", grey, {}, "PNM"},     {".pgm", grey, {cv::IMWRITE_PXM_BINARY, 0}, "PNM"},
        {".ppm", colour, {}, "PNM"},   {".pam", grey, {}, "PAM"},
        {".tiff", grey, {}, "TIFF"},   {".tiff", deep, {}, "TIFF"},
        {".webp", colour, {}, "WebP"}, {".webp", colour, {cv::IMWRITE_WEBP_QUALITY, 50}, "WebP"},
    };
    for (const auto& c : cases) {
        const Bytes bytes = encode(c.ext, c.image, c.params);
        const auto header = fima::readImageHeader(bytes);
        ASSERT_TRUE(header) << c.ext << ": " << header.error().message;
        EXPECT_EQ(std::string(header->format), c.format) << c.ext;
        EXPECT_EQ(header->width, 37) << c.ext;
        EXPECT_EQ(header->height, 23) << c.ext;
        const auto image = fima::decodeImage(bytes, cv::IMREAD_GRAYSCALE);
        ASSERT_TRUE(image) << c.ext << ": " << image.error().message;
        EXPECT_EQ(image->size(), cv::Size(37, 23)) << c.ext;
        EXPECT_EQ(image->type(), CV_8UC1) << c.ext;
    }
}

// OpenCV's PxM reader takes the byte that ends a number with it, so a '#' right after a number
// starts no comment: "30000#30000" is a width and a height. The header is read the same way:
// read as a width and a comment, this 85-byte file passed the size check as 30000 x 1 px, and
// OpenCV would go on to allocate 30000 x 30000 (900 MB, under its own limit of 2^30 pixels). A
// comment after whitespace is still one.
// (Found by fuzz_image_decode: a header read as 1 x 255 that decoded as 1 x 6.)
TEST(ImageDecode, APnmNumberEndsWhereOpenCvEndsIt) {
    const auto pgm = [](const std::string& header) {
        std::string text = header;
        text.append(64, '\x7d');
        return Bytes(text.begin(), text.end());
    };
    // The header's size, and the image decodes at it (or is refused for it).
    const auto expectSize = [](const Bytes& bytes, int width, int height) {
        const auto header = fima::readImageHeader(bytes);
        ASSERT_TRUE(header) << header.error().message;
        EXPECT_EQ(header->width, width);
        EXPECT_EQ(header->height, height);
        const auto image = fima::decodeImage(bytes, cv::IMREAD_GRAYSCALE);
        if (static_cast<std::int64_t>(width) * height > fima::ImageLimits{}.max_pixels) {
            ASSERT_FALSE(image);
            EXPECT_TRUE(contains(image.error().message, "larger than")) << image.error().message;
        } else {
            ASSERT_TRUE(image) << image.error().message;
            EXPECT_EQ(image->size(), cv::Size(width, height));
        }
    };
    expectSize(pgm("P5\n30000#30000\n1 255\n"), 30000, 30000);
    expectSize(pgm("P5\n1#6 12\n255\n"), 1, 6);
    expectSize(pgm("P5\n# a comment 99999 99999\n4 # another\n3\n255\n"), 4, 3);
}

// A PAM header is read line by line as OpenCV 4.6 reads it (a field only at a line's start, its
// value the rest of the line, decimal, each number once), and only the layouts it decodes right
// as grey are taken: its DEPTH 2 (grey and alpha) decoded as grey writes past the image's end (a
// heap overflow under valgrind), DEPTH 4 decodes a quarter of each row, MAXVAL 1 reads bytes as
// packed bits, a TUPLTYPE against DEPTH garbles it.
TEST(ImageDecode, APamHeaderIsReadAsOpenCvReadsItAndOnlyLayoutsItDecodesRightAreTaken) {
    const auto pam = [](const std::string& fields, std::size_t samples) {
        std::string text = "P7\n" + fields + "ENDHDR\n";
        text.append(samples, '\x7d');
        return Bytes(text.begin(), text.end());
    };
    const auto expectRefused = [](const Bytes& bytes, const std::string& why) {
        const auto image = fima::decodeImage(bytes, cv::IMREAD_GRAYSCALE);
        ASSERT_FALSE(image) << why;
        EXPECT_TRUE(contains(image.error().message, why)) << image.error().message;
    };
    for (const auto& [fields, samples] : std::vector<std::pair<std::string, std::size_t>>{
             {"# a comment\nWIDTH 37\nHEIGHT \n\n 23   \nDEPTH 1\nMAXVAL 255\nTUPLTYPE GRAYSCALE\n", 37 * 23},
             {"WIDTH 37\nHEIGHT 23\nDEPTH 1\nMAXVAL 65535\nTUPLTYPE GRAYSCALE\n", 37 * 23 * 2},
             {"WIDTH 37\nHEIGHT 23\nDEPTH 3\nMAXVAL 255\n", 37 * 23 * 3},
             {"WIDTH 37\nHEIGHT 23\nDEPTH 3\nMAXVAL 65535\nTUPLTYPE RGB\n", 37 * 23 * 6},
         }) {
        const auto image = fima::decodeImage(pam(fields, samples), cv::IMREAD_GRAYSCALE);
        ASSERT_TRUE(image) << fields << ": " << image.error().message;
        EXPECT_EQ(image->size(), cv::Size(37, 23)) << fields;
        EXPECT_EQ(image->at<std::uint8_t>(22, 36), 0x7d) << fields; // each sample 0x7d (0x7d7d in 16 bits)
    }
    expectRefused(pam("WIDTH 30000\nHEIGHT 30000\nDEPTH 1\nMAXVAL 255\n", 64), "larger than");
    const std::string size = "WIDTH 37\nHEIGHT 23\nMAXVAL 255\n";
    expectRefused(pam(size + "DEPTH 2\nTUPLTYPE GRAYSCALE_ALPHA\n", 37 * 23 * 2), "only DEPTH 1");
    expectRefused(pam(size + "DEPTH 4\nTUPLTYPE RGB_ALPHA\n", 37 * 23 * 4), "only DEPTH 1");
    expectRefused(pam(size + "DEPTH 3\nTUPLTYPE GRAYSCALE\n", 37 * 23 * 3), "only DEPTH 1");
    expectRefused(pam(size + "DEPTH 1\nTUPLTYPE RGB\n", 37 * 23), "only DEPTH 1");
    expectRefused(pam("WIDTH 37\nHEIGHT 23\nDEPTH 1\nMAXVAL 65535\n", 37 * 23 * 2), "only DEPTH 1");
    expectRefused(pam("WIDTH 37\nHEIGHT 23\nDEPTH 1\nMAXVAL 1\nTUPLTYPE BLACKANDWHITE\n", 37 * 23), "MAXVAL outside");
    expectRefused(pam(size + "DEPTH 1\nTUPLTYPE GREY\n", 37 * 23), "unknown TUPLTYPE");
    expectRefused(pam(size + "DEPTH 1\nWIDTH 37\n", 37 * 23), "given twice");
    expectRefused(pam(size + "DEPTH 1\nCOLOUR 1\n", 37 * 23), "unknown header field");
    for (const std::string width : {"-37", "0x25", "37 # a comment", "4294967333", ""})
        expectRefused(pam("WIDTH " + width + "\nHEIGHT 23\nDEPTH 1\nMAXVAL 255\n", 37 * 23), "not one");
    expectRefused(pam("WIDTH 37\nHEIGHT 23\nDEPTH 1\n", 37 * 23), "lacks");
    expectRefused(pam("WIDTH 37\nHEIGHT 23\nDEPTH 1\nMAXVAL 255\nTUPLTYPE" + std::string(300, 'X') + "\n", 0),
                  "longer than 8");
    expectRefused(pam(size + "DEPTH 1\nTUPLTYPE " + std::string(300, 'X') + "\n", 0), "longer than 255");
    expectRefused(Bytes{'P', '7', ' ', 'W'}, "no line break after P7");
}

TEST(ImageDecode, WhatIsNotAnImageOrIsCutShortIsRefusedWithAMessage) {
    EXPECT_FALSE(fima::decodeImage(Bytes{}, cv::IMREAD_GRAYSCALE));
    const std::string text = "GIF89a not a format this reader takes";
    const auto gif = fima::decodeImage(Bytes(text.begin(), text.end()), cv::IMREAD_GRAYSCALE);
    ASSERT_FALSE(gif);
    EXPECT_TRUE(contains(gif.error().message, "not a PNG, JPEG")) << gif.error().message;
    // Every prefix of real files: refused or decoded, never past the bytes given (ASan).
    for (const std::string ext : {".png", ".jpg", ".bmp", ".pgm", ".tiff", ".webp"}) {
        const Bytes whole = encode(ext, pattern(16, 12));
        for (std::size_t n = 0; n < std::min<std::size_t>(whole.size(), 64); ++n) {
            const Bytes prefix(whole.begin(), whole.begin() + static_cast<std::ptrdiff_t>(n));
            (void)fima::readImageHeader(prefix);
            const auto image = fima::decodeImage(prefix, cv::IMREAD_GRAYSCALE);
            if (image) { EXPECT_EQ(image->size(), cv::Size(16, 12)) << ext << " " << n; }
        }
    }
    // A size of 0 declared.
    Bytes zero = encode(".png", pattern(16, 12));
    for (int i = 16; i < 20; ++i)
        zero[static_cast<std::size_t>(i)] = 0;
    const auto z = fima::decodeImage(zero, cv::IMREAD_GRAYSCALE);
    ASSERT_FALSE(z);
    EXPECT_TRUE(contains(z.error().message, "size of 0")) << z.error().message;
}

TEST(ImageDecode, FilesAreReadWholeUpToTheirLimit) {
    const fima::testing::TempDir dir;
    const Bytes png = encode(".png", pattern(20, 10));
    dir.write("a.png", std::string(png.begin(), png.end()));
    const auto image = fima::readImageFile(dir.file("a.png"), cv::IMREAD_GRAYSCALE);
    ASSERT_TRUE(image) << image.error().message;
    EXPECT_EQ(image->size(), cv::Size(20, 10));
    const auto big = fima::readImageFile(dir.file("a.png"), cv::IMREAD_GRAYSCALE, {}, png.size() - 1);
    ASSERT_FALSE(big);
    EXPECT_TRUE(contains(big.error().message, "a.png")) << big.error().message;
    const auto missing = fima::readImageFile(dir.file("none.png"), cv::IMREAD_GRAYSCALE);
    ASSERT_FALSE(missing);
    EXPECT_TRUE(contains(missing.error().message, "none.png")) << missing.error().message;
    const Bytes jpeg = declaredJpeg(32000, 32000);
    dir.write("huge.jpg", std::string(jpeg.begin(), jpeg.end()));
    const auto huge = fima::readImageFile(dir.file("huge.jpg"), cv::IMREAD_GRAYSCALE);
    ASSERT_FALSE(huge);
    EXPECT_TRUE(contains(huge.error().message, "huge.jpg")) << huge.error().message;
}
