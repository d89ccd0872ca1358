#include "eval/readers.hpp"

#include <chrono>
#include <random>
#include <utility>

namespace fima::eval {

std::string readerKey(Reader r) {
    switch (r) {
    case Reader::DahPaper:
        return "dah-paper";
    case Reader::DahFima:
        return "dah-fima";
    case Reader::Aruco:
        return "aruco";
    case Reader::DataMatrix:
        return "dm";
    case Reader::DataMatrixBox:
        return "dmbox";
    }
    return "?";
}

std::string readerTitle(Reader r) {
    switch (r) {
    case Reader::DahPaper:
        return "DAH, paper's rule (DM + ArUco)";
    case Reader::DahFima:
        return "DAH, FiMa (all read paths)";
    case Reader::Aruco:
        return "ArUco (tag36h10)";
    case Reader::DataMatrix:
        return "Data Matrix";
    case Reader::DataMatrixBox:
        return "Data Matrix with box";
    }
    return "?";
}

marker::MarkerKind kindOf(Reader r) {
    switch (r) {
    case Reader::DahPaper:
    case Reader::DahFima:
        return marker::MarkerKind::Dah;
    case Reader::Aruco:
        return marker::MarkerKind::Aruco;
    case Reader::DataMatrix:
        return marker::MarkerKind::DataMatrix;
    case Reader::DataMatrixBox:
        return marker::MarkerKind::DataMatrixBox;
    }
    return marker::MarkerKind::Dah;
}

std::vector<Reader> readersFor(marker::MarkerKind kind) {
    std::vector<Reader> out;
    for (const Reader r : kReaders) {
        if (kindOf(r) == kind) out.push_back(r);
    }
    return out;
}

ReadOutcome judge(Reader reader, const detect::DetectionResult& result, const ViewTruth& truth) {
    ReadOutcome o;
    switch (reader) {
    case Reader::DahPaper:
    case Reader::DahFima:
        for (const auto& p : result.patterns) {
            if (p.payload != truth.payload) {
                ++o.wrong;
            } else if (!o.found) {
                o.found = true;
                o.read_by = std::string(detect::readByName(p.read_by));
            }
        }
        break;
    case Reader::Aruco:
        for (const auto& a : result.arucos) {
            o.found = o.found || a.id == truth.aruco_id;
            o.wrong += a.id == truth.aruco_id ? 0 : 1;
        }
        break;
    case Reader::DataMatrix:
    case Reader::DataMatrixBox:
        for (const auto& d : result.data_matrices) {
            o.found = o.found || d.text == truth.payload;
            o.wrong += d.text == truth.payload ? 0 : 1;
        }
        break;
    }
    return o;
}

detect::DetectorOptions readerOptions(Reader reader, std::shared_ptr<const detect::MarkerRegistry> registry) {
    detect::DetectorOptions o;
    switch (reader) {
    case Reader::DahPaper: // one decoded Data Matrix and one ArUco of the pattern: no other read path
        o.read_dm_box_alone = false;
        o.read_dm_jointly = false;
        break;
    case Reader::DahFima:
        o.registry = std::move(registry);
        break;
    case Reader::Aruco:
        o.mode = detect::DetectMode::Aruco;
        break;
    case Reader::DataMatrix:
        o.mode = detect::DetectMode::DataMatrix;
        break;
    case Reader::DataMatrixBox:
        o.mode = detect::DetectMode::DataMatrixBox;
        break;
    }
    return o;
}

Expected<std::shared_ptr<const detect::MarkerRegistry>> plantRegistry(std::vector<std::string> payloads,
                                                                      std::size_t size) {
    std::mt19937 rng(2023);
    while (payloads.size() < size)
        payloads.push_back("PLANT-" + std::to_string(rng() % 1000000000));
    auto r = detect::MarkerRegistry::build(std::move(payloads), marker::kDefaultIdCount);
    if (!r) return r.error();
    r->prepareSymbols(); // now, not in the first timed read that needs them (as fima serve does)
    return std::make_shared<const detect::MarkerRegistry>(std::move(*r));
}

MarkerReaders::MarkerReaders(const std::shared_ptr<const detect::MarkerRegistry>& registry) {
    for (const Reader r : kReaders)
        detectors_.emplace_back(readerOptions(r, registry));
}

ReadOutcome MarkerReaders::read(Reader reader, const cv::Mat& image, const ViewTruth& truth) {
    auto& d = detectors_[static_cast<std::size_t>(reader)];
    const auto t0 = std::chrono::steady_clock::now();
    d.detect(image, result_);
    const auto t1 = std::chrono::steady_clock::now();
    ReadOutcome o = judge(reader, result_, truth);
    o.time_ms = std::chrono::duration<double, std::milli>(t1 - t0).count();
    return o;
}

} // namespace fima::eval
