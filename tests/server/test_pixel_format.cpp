#include <gtest/gtest.h>

#include <linux/videodev2.h>
#include <opencv2/imgcodecs.hpp>

#include "server/camera/pixel_format.hpp"
#include "tests/support/image_bytes.hpp"

using namespace fima::server;

TEST(PixelFormat, FourccNamesAndParsing) {
    EXPECT_EQ(fourcc(PixelFormat::Grey), V4L2_PIX_FMT_GREY);
    EXPECT_EQ(pixelFormatFromFourcc(V4L2_PIX_FMT_Y10), PixelFormat::Y10);
    EXPECT_FALSE(pixelFormatFromFourcc(V4L2_PIX_FMT_RGB24));
    EXPECT_EQ(fourccName(V4L2_PIX_FMT_MJPEG), "MJPG");
    EXPECT_EQ(fourccName(0x01020341), "A???");
    EXPECT_EQ(parsePixelFormat("mjpg"), PixelFormat::Mjpeg);
    EXPECT_EQ(parsePixelFormat("y16"), PixelFormat::Y16);
    EXPECT_FALSE(parsePixelFormat("RGB3"));
}

TEST(PixelFormat, GreyWithPaddedLines) {
    const FrameLayout l{PixelFormat::Grey, 3, 2, 5};
    const std::vector<std::uint8_t> data{1, 2, 3, 99, 99, 4, 5, 6};
    auto g = toGray(l, data);
    ASSERT_TRUE(g.ok()) << g.error().message;
    EXPECT_EQ(g->cols, 3);
    EXPECT_EQ(g->at<std::uint8_t>(0, 2), 3);
    EXPECT_EQ(g->at<std::uint8_t>(1, 0), 4);
    EXPECT_TRUE(g->isContinuous());
    // One byte short of the last line.
    EXPECT_FALSE(toGray(l, std::span(data).first(7)).ok());
}

TEST(PixelFormat, TenAndSixteenBitsKeepTheirTopEightBits) {
    const FrameLayout y10{PixelFormat::Y10, 2, 1, 4};
    const std::vector<std::uint8_t> d10{0xFF, 0x03, 0x00, 0x02}; // 1023, 512
    auto g = toGray(y10, d10);
    ASSERT_TRUE(g.ok());
    EXPECT_EQ(g->at<std::uint8_t>(0, 0), 255);
    EXPECT_EQ(g->at<std::uint8_t>(0, 1), 128);
    const std::vector<std::uint8_t> bad10{0xFF, 0xFF, 0, 0}; // out of 10-bit range: clamped, not wrapped
    EXPECT_EQ(toGray(y10, bad10)->at<std::uint8_t>(0, 0), 255);
    const FrameLayout y16{PixelFormat::Y16, 2, 1, 4};
    const std::vector<std::uint8_t> d16{0x00, 0x80, 0xFF, 0x10};
    auto h = toGray(y16, d16);
    ASSERT_TRUE(h.ok());
    EXPECT_EQ(h->at<std::uint8_t>(0, 0), 0x80);
    EXPECT_EQ(h->at<std::uint8_t>(0, 1), 0x10);
}

TEST(PixelFormat, YuyvKeepsLuma) {
    const FrameLayout l{PixelFormat::Yuyv, 2, 1, 4};
    const std::vector<std::uint8_t> d{10, 128, 20, 130};
    auto g = toGray(l, d);
    ASSERT_TRUE(g.ok());
    EXPECT_EQ(g->at<std::uint8_t>(0, 0), 10);
    EXPECT_EQ(g->at<std::uint8_t>(0, 1), 20);
}

TEST(PixelFormat, MjpegDecodesAndRefusesGarbage) {
    cv::Mat img(48, 64, CV_8UC1, cv::Scalar(90));
    img(cv::Rect(10, 10, 20, 20)).setTo(200);
    std::vector<std::uint8_t> jpeg;
    ASSERT_TRUE(cv::imencode(".jpg", img, jpeg));
    const FrameLayout l{PixelFormat::Mjpeg, 64, 48, 0};
    auto g = toGray(l, jpeg);
    ASSERT_TRUE(g.ok()) << g.error().message;
    EXPECT_NEAR(g->at<std::uint8_t>(20, 20), 200, 4);
    // Wrong size for the layout, truncated, not a JPEG at all: errors, no crash.
    EXPECT_FALSE(toGray({PixelFormat::Mjpeg, 32, 48, 0}, jpeg).ok());
    EXPECT_FALSE(toGray(l, std::span(jpeg).first(jpeg.size() / 3)).ok());
    const std::vector<std::uint8_t> junk(500, 0x5A);
    EXPECT_FALSE(toGray(l, junk).ok());
}

TEST(PixelFormat, AnMjpegFrameDeclaringMoreThanTheDeviceSaidIsRefusedBeforeDecoding) {
    // A few hundred bytes that would make OpenCV allocate and fill 1 GB: refused by its header.
    const auto huge = fima::testing::declaredJpeg(32000, 32000);
    const auto g = toGray({PixelFormat::Mjpeg, 640, 480, 0}, huge);
    ASSERT_FALSE(g.ok());
    EXPECT_NE(g.error().message.find("32000 x 32000"), std::string::npos) << g.error().message;
    // The same bytes at the size the device said decode.
    const auto fits = toGray({PixelFormat::Mjpeg, 64, 48, 0}, fima::testing::declaredJpeg(64, 48));
    ASSERT_TRUE(fits.ok()) << fits.error().message;
    EXPECT_EQ(fits->size(), cv::Size(64, 48));
}

TEST(PixelFormat, LayoutsAreChecked) {
    EXPECT_FALSE(validateLayout({PixelFormat::Grey, 0, 10, 10}).ok());
    EXPECT_FALSE(validateLayout({PixelFormat::Y16, 10, 10, 19}).ok()); // a line too short
    EXPECT_TRUE(validateLayout({PixelFormat::Y16, 10, 10, 20}).ok());
    EXPECT_TRUE(validateLayout({PixelFormat::Mjpeg, 10, 10, 0}).ok());
}
