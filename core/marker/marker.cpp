#include "core/marker/marker.hpp"

#include <cmath>
#include <cstdio>
#include <string>

#include "core/marker/datamatrix_writer.hpp"
#include "core/marker/tag36h10.hpp"

namespace fima::marker {
namespace {

std::string mm(double value) {
    char buf[32];
    std::snprintf(buf, sizeof buf, "%.3g mm", value);
    return buf;
}

Quad squareQuad(WorldPoint centre, double side) {
    const double h = side / 2;
    return {WorldPoint{centre.x - h, centre.y + h}, WorldPoint{centre.x + h, centre.y + h},
            WorldPoint{centre.x + h, centre.y - h}, WorldPoint{centre.x - h, centre.y - h}};
}

// Builds the ink of one marker; all positions in world millimetres, converted to page ones here.
class InkBuilder {
  public:
    InkBuilder(double side_mm, double quiet_mm) : half_(side_mm / 2), quiet_(quiet_mm) {}

    // A grid of modules whose top-left corner is at world `top_left`; one rectangle per row run.
    void grid(const ModuleGrid& modules, WorldPoint top_left, double module) {
        const WorldPoint origin = page(top_left);
        for (int r = 0; r < modules.size(); ++r) {
            for (int c = 0; c < modules.size();) {
                if (!modules.black(r, c)) {
                    ++c;
                    continue;
                }
                int end = c;
                while (end < modules.size() && modules.black(r, end))
                    ++end;
                ink_.push_back({origin.x + c * module, origin.y + r * module, (end - c) * module, module});
                c = end;
            }
        }
    }

    // A square ring centred on `centre`: outer side `side`, black band `thickness`.
    void box(WorldPoint centre, double side, double thickness) {
        const WorldPoint tl = page({centre.x - side / 2, centre.y + side / 2});
        const double inner = side - 2 * thickness;
        ink_.push_back({tl.x, tl.y, side, thickness});                                 // top
        ink_.push_back({tl.x, tl.y + side - thickness, side, thickness});              // bottom
        ink_.push_back({tl.x, tl.y + thickness, thickness, inner});                    // left
        ink_.push_back({tl.x + side - thickness, tl.y + thickness, thickness, inner}); // right
    }

    [[nodiscard]] WorldPoint page(WorldPoint w) const { return {w.x + half_ + quiet_, half_ + quiet_ - w.y}; }
    std::vector<InkRect> take() { return std::move(ink_); }

  private:
    double half_;
    double quiet_;
    std::vector<InkRect> ink_;
};

// Encodes the given texts as Data Matrix symbols of one common size.
Expected<std::vector<DataMatrixSymbol>> encodeSameSize(const std::vector<std::string>& texts) {
    std::vector<DataMatrixSymbol> symbols;
    int size = 0;
    for (const auto& t : texts) {
        auto s = encodeDataMatrix(t);
        if (!s) return s.error();
        size = std::max(size, s->modules.size());
        symbols.push_back(std::move(*s));
    }
    for (std::size_t i = 0; i < texts.size(); ++i) {
        if (symbols[i].modules.size() == size) continue;
        auto s = encodeDataMatrix(texts[i], size);
        if (!s) return s.error();
        symbols[i] = std::move(*s);
    }
    return symbols;
}

// Data Matrix module when a symbol of `n` modules and its quiet zone fill the inside of a finder
// box whose outer side is `box_side` (the DAH's proportions, reused by the dmbox kind).
double boxedModule(double box_side, int n) {
    const double inner = box_side * (dah::kCellUnits - 2 * dah::kBoxThicknessUnits) / dah::kCellUnits;
    return inner / (n + 2 * dah::kDmQuietModules);
}

// The error for a module below the minimum, naming the marker size that would be enough.
Error moduleTooSmall(std::string_view what, double module, double min_module, double size_needed) {
    return invalidArgument(std::string(what) + " modules would be " + mm(module) + ", below the " + mm(min_module) +
                           " minimum: use a size of " + mm(std::ceil(size_needed * 10 - 1e-9) / 10) +
                           " or more, or a smaller minimum module");
}

Status checkRequest(const MarkerRequest& req) {
    if (!(req.size_mm > 0) || !std::isfinite(req.size_mm) || req.size_mm > 2000) {
        return invalidArgument("marker size must be between 0 and 2000 mm (got " + mm(req.size_mm) + ")");
    }
    if (!(req.min_module_mm > 0) || !std::isfinite(req.min_module_mm)) {
        return invalidArgument("minimum module size must be positive");
    }
    if (auto st = validateIdCount(req.id_count); !st) return st;
    const bool needs_payload = req.kind != MarkerKind::Aruco || !req.aruco_id;
    if (needs_payload) {
        if (auto st = validatePayload(req.payload); !st) return st;
    }
    if (req.kind == MarkerKind::Aruco && req.aruco_id && !req.payload.empty()) {
        return invalidArgument("give either a payload or an ArUco id, not both");
    }
    return Done{};
}

Expected<Marker> buildDah(Marker m) {
    const MarkerRequest& req = m.request;
    const double a = req.size_mm / dah::kGridUnits;
    const double cell = dah::kCellUnits * a;
    const double offset = (dah::kCellUnits + dah::kGapUnits) * a / 2; // cell centre from the middle
    m.aruco_module_mm = a;
    m.quiet_zone_mm = dah::kQuietZoneUnits * a;

    // Smallest symbol first, so that a marker too small for any Data Matrix says so plainly.
    // (The 10x10 module, a/2, is always smaller than the ArUco module a.)
    if (const double d10 = dahDataMatrixModuleMm(req.size_mm, 10); d10 < req.min_module_mm) {
        const double need = req.size_mm * req.min_module_mm / d10;
        return moduleTooSmall("at " + mm(req.size_mm) + " even the smallest Data Matrix's", d10, req.min_module_mm,
                              need);
    }
    auto symbols = dahDataMatrixSymbols(req.payload);
    if (!symbols) {
        const DahCapacity cap = dahCapacity(req.size_mm, req.min_module_mm);
        return Error{Error::Code::CapacityExceeded, "payload of " + std::to_string(req.payload.size()) +
                                                        " bytes does not fit any square Data Matrix; at " +
                                                        mm(req.size_mm) + " a DAH holds up to " +
                                                        std::to_string(cap.ascii_chars) + " ASCII characters or " +
                                                        std::to_string(cap.utf8_bytes) + " UTF-8 bytes"};
    }
    const int n = (*symbols)[0].modules.size();
    const double d = dahDataMatrixModuleMm(req.size_mm, n);
    if (d < req.min_module_mm) {
        const DahCapacity cap = dahCapacity(req.size_mm, req.min_module_mm);
        return Error{Error::Code::CapacityExceeded,
                     "payload needs a " + std::to_string(n) + "x" + std::to_string(n) +
                         " Data Matrix whose modules would be " + mm(d) + " at " + mm(req.size_mm) + ", below the " +
                         mm(req.min_module_mm) + " minimum; this size holds up to " + std::to_string(cap.ascii_chars) +
                         " ASCII characters or " + std::to_string(cap.utf8_bytes) +
                         " UTF-8 bytes (use a larger size or a smaller minimum module)"};
    }
    m.dm_module_mm = d;

    auto ids = markerIds(req.payload, req.id_count);
    if (!ids) return ids.error();
    m.ids = *ids;
    auto tr_marker = tag36h10Marker(ids->top_right);
    auto bl_marker = tag36h10Marker(ids->bottom_left);
    if (!tr_marker || !bl_marker) return Error{Error::Code::Internal, "id mapping gave an id out of range"};

    const WorldPoint c_tl{-offset, offset}, c_tr{offset, offset}, c_br{offset, -offset}, c_bl{-offset, -offset};
    const double box_t = dah::kBoxThicknessUnits * a;
    const double sym = n * d;
    InkBuilder ink(req.size_mm, m.quiet_zone_mm);
    ink.grid(*tr_marker, squareQuad(c_tr, cell)[0], a);
    ink.grid(*bl_marker, squareQuad(c_bl, cell)[0], a);
    ink.box(c_tl, cell, box_t);
    ink.box(c_br, cell, box_t);
    ink.grid((*symbols)[0].modules, squareQuad(c_tl, sym)[0], d);
    ink.grid((*symbols)[1].modules, squareQuad(c_br, sym)[0], d);
    m.ink = ink.take();

    m.quads = {{"pattern", squareQuad({0, 0}, req.size_mm)},
               {"aruco_top_right", squareQuad(c_tr, cell)},
               {"aruco_bottom_left", squareQuad(c_bl, cell)},
               {"box_top_left", squareQuad(c_tl, cell)},
               {"box_bottom_right", squareQuad(c_br, cell)},
               {"box_top_left_inner", squareQuad(c_tl, cell - 2 * box_t)},
               {"box_bottom_right_inner", squareQuad(c_br, cell - 2 * box_t)},
               {"dm_top_left", squareQuad(c_tl, sym)},
               {"dm_bottom_right", squareQuad(c_br, sym)}};
    const std::string tl_text = std::string(1, dah::kTopLeftPrefix) + req.payload;
    const std::string br_text = std::string(1, dah::kBottomRightPrefix) + req.payload;
    m.data_matrices = {{"dm_top_left", tl_text, (*symbols)[0].modules, (*symbols)[0].data_codewords},
                       {"dm_bottom_right", br_text, (*symbols)[1].modules, (*symbols)[1].data_codewords}};
    return m;
}

Expected<Marker> buildAruco(Marker m) {
    const MarkerRequest& req = m.request;
    int id = 0;
    if (req.aruco_id) {
        id = *req.aruco_id;
    } else {
        auto ids = markerIds(req.payload, req.id_count);
        if (!ids) return ids.error();
        m.ids = *ids;
        id = ids->top_right;
    }
    auto modules = tag36h10Marker(id);
    if (!modules) return modules.error();
    const double a = req.size_mm / kTag36h10Modules;
    if (a < req.min_module_mm) {
        return moduleTooSmall("ArUco", a, req.min_module_mm, req.min_module_mm * kTag36h10Modules);
    }
    m.aruco_id = id;
    m.aruco_module_mm = a;
    m.quiet_zone_mm = a;
    InkBuilder ink(req.size_mm, m.quiet_zone_mm);
    const Quad q = squareQuad({0, 0}, req.size_mm);
    ink.grid(*modules, q[0], a);
    m.ink = ink.take();
    m.quads = {{"aruco", q}};
    return m;
}

Expected<Marker> buildDataMatrix(Marker m, bool boxed) {
    const MarkerRequest& req = m.request;
    auto symbol = encodeDataMatrix(req.payload);
    if (!symbol) return symbol.error();
    const int n = symbol->modules.size();
    const double d = boxed ? boxedModule(req.size_mm, n) : req.size_mm / n;
    if (d < req.min_module_mm) {
        const double per_mm = d / req.size_mm;
        return moduleTooSmall("the " + std::to_string(n) + "x" + std::to_string(n) + " Data Matrix's", d,
                              req.min_module_mm, req.min_module_mm / per_mm);
    }
    m.dm_module_mm = d;
    const Quad q = squareQuad({0, 0}, req.size_mm);
    const Quad sym = squareQuad({0, 0}, n * d);
    if (boxed) {
        const double box_t = req.size_mm * dah::kBoxThicknessUnits / dah::kCellUnits;
        m.quiet_zone_mm = req.size_mm * dah::kQuietZoneUnits / dah::kCellUnits;
        InkBuilder ink(req.size_mm, m.quiet_zone_mm);
        ink.box({0, 0}, req.size_mm, box_t);
        ink.grid(symbol->modules, sym[0], d);
        m.ink = ink.take();
        m.quads = {{"box", q}, {"box_inner", squareQuad({0, 0}, req.size_mm - 2 * box_t)}, {"dm", sym}};
    } else {
        m.quiet_zone_mm = 2 * d;
        InkBuilder ink(req.size_mm, m.quiet_zone_mm);
        ink.grid(symbol->modules, sym[0], d);
        m.ink = ink.take();
        m.quads = {{"dm", sym}};
    }
    m.data_matrices = {{"dm", req.payload, symbol->modules, symbol->data_codewords}};
    return m;
}

} // namespace

std::string_view kindName(MarkerKind kind) {
    switch (kind) {
    case MarkerKind::Dah:
        return "dah";
    case MarkerKind::Aruco:
        return "aruco";
    case MarkerKind::DataMatrix:
        return "dm";
    case MarkerKind::DataMatrixBox:
        return "dmbox";
    }
    return "?";
}

std::optional<MarkerKind> parseKind(std::string_view name) {
    for (auto k : {MarkerKind::Dah, MarkerKind::Aruco, MarkerKind::DataMatrix, MarkerKind::DataMatrixBox}) {
        if (kindName(k) == name) return k;
    }
    return std::nullopt;
}

const NamedQuad* Marker::quad(std::string_view name) const {
    for (const auto& q : quads) {
        if (q.name == name) return &q;
    }
    return nullptr;
}

double dahDataMatrixModuleMm(double size_mm, int symbol_size) {
    return boxedModule(size_mm * dah::kCellUnits / dah::kGridUnits, symbol_size);
}

DahCapacity dahCapacity(double size_mm, double min_module_mm) {
    DahCapacity cap;
    if (size_mm / dah::kGridUnits < min_module_mm) return cap; // the ArUco modules are too small
    for (int n : squareDataMatrixSizes()) {
        const double d = dahDataMatrixModuleMm(size_mm, n);
        if (d < min_module_mm) break;
        cap.symbol_size = n;
        cap.module_mm = d;
        cap.data_codewords = dataMatrixDataCodewords(n);
    }
    if (cap.symbol_size == 0) return cap;
    // ASCII mode spends at most one codeword per printable character; the prefix takes one.
    cap.ascii_chars = cap.data_codewords - 1;
    // Base256: prefix, latch, one length byte (two past 249 bytes), then the bytes.
    const int b256 = cap.data_codewords - 3;
    cap.utf8_bytes = b256 > 249 ? b256 - 1 : b256;
    return cap;
}

WorldPoint worldToPage(const Marker& marker, WorldPoint p) {
    const double half = marker.request.size_mm / 2;
    return {p.x + half + marker.quiet_zone_mm, half + marker.quiet_zone_mm - p.y};
}

Expected<Marker> buildMarker(const MarkerRequest& request) {
    if (auto st = checkRequest(request); !st) return st.error();
    Marker m;
    m.request = request;
    switch (request.kind) {
    case MarkerKind::Dah:
        return buildDah(std::move(m));
    case MarkerKind::Aruco:
        return buildAruco(std::move(m));
    case MarkerKind::DataMatrix:
        return buildDataMatrix(std::move(m), false);
    case MarkerKind::DataMatrixBox:
        return buildDataMatrix(std::move(m), true);
    }
    return invalidArgument("unknown marker kind");
}

Expected<std::array<DataMatrixSymbol, 2>> dahDataMatrixSymbols(std::string_view payload) {
    auto symbols = encodeSameSize(
        {std::string(1, dah::kTopLeftPrefix).append(payload), std::string(1, dah::kBottomRightPrefix).append(payload)});
    if (!symbols) return symbols.error();
    return std::array<DataMatrixSymbol, 2>{std::move((*symbols)[0]), std::move((*symbols)[1])};
}

} // namespace fima::marker
