#include <gtest/gtest.h>

#include <cmath>

#include "core/marker/marker.hpp"

using namespace fima::marker;

namespace {
Marker makeDah(const std::string& payload, double size = 50) {
    MarkerRequest r;
    r.payload = payload;
    r.size_mm = size;
    auto m = buildMarker(r);
    EXPECT_TRUE(m.ok()) << (m.ok() ? "" : m.error().message);
    return std::move(m).value();
}
void expectQuad(const Marker& m, const std::string& name, double x0, double y0, double x1, double y1) {
    const NamedQuad* q = m.quad(name);
    ASSERT_NE(q, nullptr) << name;
    const double tol = 1e-9;
    EXPECT_NEAR(q->corners[0].x, x0, tol) << name; // top-left
    EXPECT_NEAR(q->corners[0].y, y1, tol) << name;
    EXPECT_NEAR(q->corners[1].x, x1, tol) << name; // top-right
    EXPECT_NEAR(q->corners[1].y, y1, tol) << name;
    EXPECT_NEAR(q->corners[2].x, x1, tol) << name; // bottom-right
    EXPECT_NEAR(q->corners[2].y, y0, tol) << name;
    EXPECT_NEAR(q->corners[3].x, x0, tol) << name; // bottom-left
    EXPECT_NEAR(q->corners[3].y, y0, tol) << name;
}
double overlap(const InkRect& a, const InkRect& b) {
    const double w = std::min(a.x + a.width, b.x + b.width) - std::max(a.x, b.x);
    const double h = std::min(a.y + a.height, b.y + b.height) - std::max(a.y, b.y);
    return (w > 0 && h > 0) ? w * h : 0;
}
} // namespace

TEST(DahGeometry, CornersOnTheSeventeenUnitGrid) {
    const Marker m = makeDah("DAH-pattern");
    const double a = 50.0 / 17;
    EXPECT_NEAR(m.aruco_module_mm, a, 1e-12);
    EXPECT_NEAR(m.quiet_zone_mm, a, 1e-12);
    expectQuad(m, "pattern", -25, -25, 25, 25);
    expectQuad(m, "aruco_top_right", 0.5 * a, 0.5 * a, 8.5 * a, 8.5 * a);
    expectQuad(m, "aruco_bottom_left", -8.5 * a, -8.5 * a, -0.5 * a, -0.5 * a);
    expectQuad(m, "box_top_left", -8.5 * a, 0.5 * a, -0.5 * a, 8.5 * a);
    expectQuad(m, "box_bottom_right", 0.5 * a, -8.5 * a, 8.5 * a, -0.5 * a);
    expectQuad(m, "box_top_left_inner", -8 * a, a, -a, 8 * a);
    const double d = m.dm_module_mm, half = 8 * d; // 16x16 symbol
    expectQuad(m, "dm_top_left", -4.5 * a - half, 4.5 * a - half, -4.5 * a + half, 4.5 * a + half);
    expectQuad(m, "dm_bottom_right", 4.5 * a - half, -4.5 * a - half, 4.5 * a + half, -4.5 * a + half);
}

TEST(DahGeometry, ContentIdsAndPrefixes) {
    const Marker m = makeDah("DAH-pattern");
    ASSERT_TRUE(m.ids.has_value());
    EXPECT_EQ(m.ids->top_right, 134);
    EXPECT_EQ(m.ids->bottom_left, 479);
    ASSERT_EQ(m.data_matrices.size(), 2u);
    EXPECT_EQ(m.data_matrices[0].text, "%DAH-pattern");
    EXPECT_EQ(m.data_matrices[1].text, "&DAH-pattern");
    EXPECT_EQ(m.data_matrices[0].modules.size(), 16);
    EXPECT_EQ(m.data_matrices[1].modules.size(), 16);
}

// The product's figure: on a 50 mm pattern a 12-character payload has DM modules >= 0.9 mm and
// ArUco modules >= 2.5 mm, whatever its characters.
TEST(DahGeometry, TwelveCharactersAtFiftyMillimetres) {
    for (const char* p : {"ABCDEFGHIJKL", "abcdefghijkl", "a!b@c#d$e%f^", "123456789012", "ST-042/DOCK1"}) {
        const Marker m = makeDah(p);
        EXPECT_GE(m.dm_module_mm, 0.9) << p;
        EXPECT_GE(m.aruco_module_mm, 2.5) << p;
        EXPECT_EQ(m.data_matrices[0].modules.size(), m.data_matrices[1].modules.size()) << p;
    }
}

TEST(DahGeometry, ModuleFormula) {
    // d = 7a / (n + 4), a = S / 17.
    EXPECT_NEAR(dahDataMatrixModuleMm(50, 18), 7 * (50.0 / 17) / 22, 1e-12);
    EXPECT_NEAR(dahDataMatrixModuleMm(100, 10), 7 * (100.0 / 17) / 14, 1e-12);
}

TEST(DahGeometry, InkIsDisjointAndInsideThePattern) {
    const Marker m = makeDah("DAH-pattern");
    const double q = m.quiet_zone_mm, s = m.request.size_mm;
    double area = 0;
    for (std::size_t i = 0; i < m.ink.size(); ++i) {
        const auto& r = m.ink[i];
        EXPECT_GE(r.x, q - 1e-9);
        EXPECT_GE(r.y, q - 1e-9);
        EXPECT_LE(r.x + r.width, q + s + 1e-9);
        EXPECT_LE(r.y + r.height, q + s + 1e-9);
        area += r.width * r.height;
        for (std::size_t j = i + 1; j < m.ink.size(); ++j)
            ASSERT_LT(overlap(r, m.ink[j]), 1e-9) << i << " " << j;
    }
    // The four sub-markers' ink: two ArUco markers, two box rings, two symbols; less than the page.
    EXPECT_GT(area, 0.3 * s * s);
    EXPECT_LT(area, 0.8 * s * s);
}

TEST(DahCapacity, FiftyMillimetres) {
    const DahCapacity cap = dahCapacity(50);
    EXPECT_EQ(cap.symbol_size, 18);
    EXPECT_EQ(cap.data_codewords, 18);
    EXPECT_EQ(cap.ascii_chars, 17);
    EXPECT_EQ(cap.utf8_bytes, 15);
    EXPECT_NEAR(cap.module_mm, 0.936, 1e-3);
    EXPECT_EQ(dahCapacity(50, 0.5).symbol_size, 36);
    EXPECT_EQ(dahCapacity(20).symbol_size, 0);
}

TEST(DahCapacity, ExactlyTheCapacityFitsAndOneMoreIsRefused) {
    const DahCapacity cap = dahCapacity(50);
    MarkerRequest r;
    // Mixed case and punctuation: no C40/Text compaction, one codeword per character.
    const std::string cycle = "aA1!";
    for (int i = 0; i < cap.ascii_chars; ++i)
        r.payload += cycle[static_cast<std::size_t>(i) % cycle.size()];
    EXPECT_TRUE(buildMarker(r).ok());
    r.payload += 'b';
    auto m = buildMarker(r);
    ASSERT_FALSE(m.ok());
    EXPECT_EQ(m.error().code, fima::Error::Code::CapacityExceeded);
    EXPECT_NE(m.error().message.find("up to 17 ASCII characters or 15 UTF-8 bytes"), std::string::npos)
        << m.error().message;
}

TEST(MarkerRequestValidation, RefusesWhatCannotBePrintedOrRead) {
    auto refuse = [](const MarkerRequest& r, const std::string& fragment) {
        auto m = buildMarker(r);
        ASSERT_FALSE(m.ok()) << fragment;
        EXPECT_NE(m.error().message.find(fragment), std::string::npos) << m.error().message;
    };
    MarkerRequest base;
    base.payload = "DAH-pattern";
    MarkerRequest r = base;
    r.payload = "";
    refuse(r, "payload is empty");
    r = base;
    r.size_mm = 20;
    refuse(r, "use a size of 30.6 mm or more");
    r = base;
    r.size_mm = -5;
    refuse(r, "marker size must be");
    r = base;
    r.id_count = 1;
    refuse(r, "between 2 and 2320");
    r = base;
    r.min_module_mm = 0;
    refuse(r, "minimum module");
    r = base;
    r.kind = MarkerKind::Aruco;
    r.aruco_id = 3;
    refuse(r, "either a payload or an ArUco id");
    r.payload.clear();
    r.aruco_id = 2320;
    refuse(r, "between 0 and 2319");
}

TEST(ComparisonMarkers, SameOuterSize) {
    MarkerRequest r;
    r.size_mm = 50;
    r.kind = MarkerKind::Aruco;
    r.aruco_id = 134;
    Marker aruco = buildMarker(r).value();
    EXPECT_EQ(*aruco.aruco_id, 134);
    EXPECT_NEAR(aruco.aruco_module_mm, 50.0 / 8, 1e-12);
    expectQuad(aruco, "aruco", -25, -25, 25, 25);

    r.aruco_id.reset();
    r.payload = "DAH-pattern";
    EXPECT_EQ(*buildMarker(r)->aruco_id, 134); // CRC32 mod K, as the DAH's top-right id

    r.kind = MarkerKind::DataMatrix;
    Marker dm = buildMarker(r).value();
    EXPECT_EQ(dm.data_matrices[0].text, "DAH-pattern"); // no prefix on a bare Data Matrix
    EXPECT_NEAR(dm.dm_module_mm * dm.data_matrices[0].modules.size(), 50, 1e-9);
    expectQuad(dm, "dm", -25, -25, 25, 25);

    r.kind = MarkerKind::DataMatrixBox;
    Marker box = buildMarker(r).value();
    expectQuad(box, "box", -25, -25, 25, 25);
    expectQuad(box, "box_inner", -25 + 50.0 / 16, -25 + 50.0 / 16, 25 - 50.0 / 16, 25 - 50.0 / 16);
    const int n = box.data_matrices[0].modules.size();
    EXPECT_NEAR(box.dm_module_mm, (50 - 2 * 50.0 / 16) / (n + 4), 1e-12);
}

TEST(MarkerKinds, NamesRoundTrip) {
    for (auto k : {MarkerKind::Dah, MarkerKind::Aruco, MarkerKind::DataMatrix, MarkerKind::DataMatrixBox}) {
        EXPECT_EQ(parseKind(kindName(k)), k);
    }
    EXPECT_FALSE(parseKind("qr").has_value());
}
