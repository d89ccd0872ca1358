#include "core/detect/aruco/aruco_dictionary.hpp"

#include <algorithm>
#include <bit>
#include <filesystem>

#include "core/marker/tag36h10.hpp"

namespace fima::detect {
namespace {

// OpenCV's bit matrix (1 = white) of one bytesList row, as a row-major word.
std::uint64_t wordFromBits(const cv::Mat& bits) {
    std::uint64_t w = 0;
    for (int r = 0; r < bits.rows; ++r) {
        for (int c = 0; c < bits.cols; ++c) {
            if (bits.at<uchar>(r, c) != 0) w |= std::uint64_t{1} << (r * bits.cols + c);
        }
    }
    return w;
}

// The least distance between two codes in any rotation, and between a code and its own
// rotations (which would make the orientation ambiguous).
template <typename Popcount>
int leastDistanceWith(const std::vector<std::array<std::uint64_t, 4>>& codes, int bits, Popcount popcount) {
    int least = bits * bits;
    for (std::size_t i = 0; i < codes.size(); ++i) {
        for (std::size_t k = 1; k < 4; ++k)
            least = std::min(least, popcount(codes[i][0] ^ codes[i][k]));
        for (std::size_t j = i + 1; j < codes.size(); ++j) {
            for (const auto w : codes[j])
                least = std::min(least, popcount(codes[i][0] ^ w));
        }
    }
    return least;
}

#if defined(__x86_64__)
__attribute__((target("popcnt"))) int leastDistancePopcnt(const std::vector<std::array<std::uint64_t, 4>>& codes,
                                                          int bits) {
    return leastDistanceWith(codes, bits, [](std::uint64_t w) { return __builtin_popcountll(w); });
}
#endif

int leastDistance(const std::vector<std::array<std::uint64_t, 4>>& codes, int bits) {
#if defined(__x86_64__)
    if (__builtin_cpu_supports("popcnt")) return leastDistancePopcnt(codes, bits);
#endif
    return leastDistanceWith(codes, bits, [](std::uint64_t w) { return std::popcount(w); });
}

} // namespace

std::uint64_t rotateBitsClockwise(std::uint64_t word, int bits) {
    // Clockwise: the new (r, c) is the old (bits-1-c, r).
    std::uint64_t out = 0;
    for (int r = 0; r < bits; ++r) {
        for (int c = 0; c < bits; ++c) {
            if ((word >> ((bits - 1 - c) * bits + r)) & 1U) out |= std::uint64_t{1} << (r * bits + c);
        }
    }
    return out;
}

ArucoDictionary::ArucoDictionary(std::string name, const cv::aruco::Dictionary& dictionary)
    : name_(std::move(name)), bits_(dictionary.markerSize) {
    codes_.reserve(static_cast<std::size_t>(dictionary.bytesList.rows));
    for (int id = 0; id < dictionary.bytesList.rows; ++id) {
        const cv::Mat bits = cv::aruco::Dictionary::getBitsFromByteList(dictionary.bytesList.row(id), bits_);
        std::array<std::uint64_t, 4> rot{};
        rot[0] = wordFromBits(bits);
        for (int k = 1; k < 4; ++k)
            rot[static_cast<std::size_t>(k)] = rotateBitsClockwise(rot[static_cast<std::size_t>(k - 1)], bits_);
        codes_.push_back(rot);
    }
    min_distance_ = leastDistance(codes_, bits_);
    buildChunkIndex();
}

void ArucoDictionary::buildChunkIndex() {
    const int word_bits = bits_ * bits_;
    const int distance = std::max(0, (min_distance_ - 1) / 2);
    const int chunks = distance + 1;
    if ((word_bits + chunks - 1) / chunks > 16) return; // tables too large: match() alone
    index_distance_ = distance;
    chunk_first_.resize(static_cast<std::size_t>(chunks) + 1);
    for (int k = 0; k <= chunks; ++k)
        chunk_first_[static_cast<std::size_t>(k)] = k * word_bits / chunks;
    chunk_starts_.assign(static_cast<std::size_t>(chunks), {});
    chunk_entries_.assign(static_cast<std::size_t>(chunks), {});
    for (std::size_t k = 0; k < static_cast<std::size_t>(chunks); ++k) {
        const int first = chunk_first_[k], width = chunk_first_[k + 1] - first;
        const std::uint64_t mask = (std::uint64_t{1} << width) - 1;
        auto& starts = chunk_starts_[k];
        auto& entries = chunk_entries_[k];
        starts.assign((std::size_t{1} << width) + 1, 0);
        for (const auto& rotations : codes_) {
            for (const std::uint64_t w : rotations)
                ++starts[static_cast<std::size_t>((w >> first) & mask) + 1];
        }
        for (std::size_t v = 1; v < starts.size(); ++v)
            starts[v] += starts[v - 1];
        entries.resize(codes_.size() * 4);
        std::vector<std::uint32_t> next(starts.begin(), starts.end() - 1);
        for (std::size_t id = 0; id < codes_.size(); ++id) {
            for (std::size_t r = 0; r < 4; ++r) {
                const auto v = static_cast<std::size_t>((codes_[id][r] >> first) & mask);
                entries[next[v]++] = static_cast<std::uint32_t>(id * 4 + r);
            }
        }
    }
}

std::optional<ArucoMatch> ArucoDictionary::matchWithin(std::uint64_t observed, int max_hamming) const {
    if (max_hamming < 0) return std::nullopt;
    if (max_hamming <= index_distance_) {
        bool near = false;
        for (std::size_t k = 0; k < chunk_entries_.size() && !near; ++k) {
            const int first = chunk_first_[k], width = chunk_first_[k + 1] - first;
            const auto v = static_cast<std::size_t>((observed >> first) & ((std::uint64_t{1} << width) - 1));
            const auto& entries = chunk_entries_[k];
            for (std::uint32_t e = chunk_starts_[k][v]; e < chunk_starts_[k][v + 1]; ++e) {
                const std::uint32_t entry = entries[e];
                if (std::popcount(observed ^ codes_[entry / 4][entry % 4]) <= max_hamming) {
                    near = true;
                    break;
                }
            }
        }
        if (!near) return std::nullopt;
    }
    const ArucoMatch m = match(observed);
    if (m.id < 0 || m.hamming > max_hamming) return std::nullopt;
    return m;
}

std::shared_ptr<const ArucoDictionary> ArucoDictionary::tag36h10() {
    static const auto dictionary = std::make_shared<const ArucoDictionary>("tag36h10", *marker::tag36h10Dictionary());
    return dictionary;
}

Expected<std::shared_ptr<const ArucoDictionary>> ArucoDictionary::byName(const std::string& name) {
    if (name == "tag36h10") return tag36h10();
    const std::pair<const char*, cv::aruco::PREDEFINED_DICTIONARY_NAME> predefined[] = {
        {"tag36h11", cv::aruco::DICT_APRILTAG_36h11},
        {"DICT_6X6_250", cv::aruco::DICT_6X6_250},
        {"DICT_ARUCO_ORIGINAL", cv::aruco::DICT_ARUCO_ORIGINAL},
        {"DICT_4X4_50", cv::aruco::DICT_4X4_50},
        {"DICT_5X5_100", cv::aruco::DICT_5X5_100},
    };
    for (const auto& [n, id] : predefined) {
        if (name == n) return std::make_shared<const ArucoDictionary>(n, *cv::aruco::getPredefinedDictionary(id));
    }
    if (!std::filesystem::is_regular_file(name)) {
        return invalidArgument("unknown dictionary '" + name +
                               "' (use tag36h10, tag36h11, DICT_6X6_250, DICT_ARUCO_ORIGINAL, DICT_4X4_50, "
                               "DICT_5X5_100 or a dictionary .yml file)");
    }
    try {
        cv::FileStorage fs(name, cv::FileStorage::READ);
        cv::aruco::Dictionary d;
        if (!fs.isOpened() || !d.readDictionary(fs.root()) || d.bytesList.rows == 0 || d.markerSize < 3 ||
            d.markerSize > 8) {
            return invalidArgument("cannot read a dictionary from " + name);
        }
        return std::make_shared<const ArucoDictionary>(std::filesystem::path(name).filename().string(), d);
    } catch (const cv::Exception& e) { return invalidArgument("cannot read a dictionary from " + name + ": " + e.msg); }
}

namespace {
// The nearest-code search, compiled twice on x86-64: with the POPCNT instruction where the CPU
// has it (chosen at run time), and portable where not (Debian's amd64 baseline lacks it).
template <typename Popcount>
ArucoMatch nearestCode(const std::vector<std::array<std::uint64_t, 4>>& codes, std::uint64_t observed, int bits,
                       Popcount popcount) {
    ArucoMatch best;
    best.hamming = bits * bits + 1;
    best.next_hamming = best.hamming;
    // Each code's least distance over its rotations without a branch (a new best or second best
    // is rare); the best code's rotation, the first at its distance, afterwards.
    for (std::size_t id = 0; id < codes.size(); ++id) {
        const auto& c = codes[id];
        const int d = std::min(std::min(popcount(observed ^ c[0]), popcount(observed ^ c[1])),
                               std::min(popcount(observed ^ c[2]), popcount(observed ^ c[3])));
        if (d < best.next_hamming) {
            if (d < best.hamming) {
                best.next_hamming = best.hamming;
                best.hamming = d;
                best.id = static_cast<int>(id);
            } else {
                best.next_hamming = d;
            }
        }
    }
    if (best.id >= 0) {
        const auto& c = codes[static_cast<std::size_t>(best.id)];
        while (popcount(observed ^ c[static_cast<std::size_t>(best.rotation)]) != best.hamming)
            ++best.rotation;
    }
    return best;
}

#if defined(__x86_64__)
__attribute__((target("popcnt"))) ArucoMatch nearestCodePopcnt(const std::vector<std::array<std::uint64_t, 4>>& codes,
                                                               std::uint64_t observed, int bits) {
    return nearestCode(codes, observed, bits, [](std::uint64_t w) { return __builtin_popcountll(w); });
}
#endif
} // namespace

ArucoMatch ArucoDictionary::match(std::uint64_t observed) const {
#if defined(__x86_64__)
    static const bool has_popcnt = __builtin_cpu_supports("popcnt");
    if (has_popcnt) return nearestCodePopcnt(codes_, observed, bits_);
#endif
    return nearestCode(codes_, observed, bits_, [](std::uint64_t w) { return std::popcount(w); });
}

} // namespace fima::detect
