// An ArUco-style dictionary for fast decoding: each code's 4 rotations as 64-bit words, the
// nearest code found by popcount. Built from an OpenCV dictionary (FiMa's tag36h10 by default).
// Thread-safety: immutable after construction; thread-safe to share.
#pragma once

#include <cstdint>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include <opencv2/aruco.hpp>

#include "core/common/expected.hpp"

namespace fima::detect {

struct ArucoMatch {
    int id = -1;
    int rotation = 0;     // the observed bits equal code `id` rotated clockwise this many quarter turns
    int hamming = 0;      // bits differing from the code
    int next_hamming = 0; // bits differing from the nearest other code (any rotation)
};

class ArucoDictionary {
  public:
    // `bits` data bits per side (6 for 36h10); `codes` rows of OpenCV's bytesList format.
    ArucoDictionary(std::string name, const cv::aruco::Dictionary& dictionary);

    // FiMa's tag36h10 (docs/dah-pattern.md §3), built once.
    static std::shared_ptr<const ArucoDictionary> tag36h10();
    // By name: tag36h10, tag36h11, DICT_6X6_250, DICT_ARUCO_ORIGINAL (OpenCV's own orientation
    // for all but tag36h10), or a dictionary YAML file as written by OpenCV (`markersize`,
    // `maxCorrectionBits`, `marker_N` rows of bits).
    static Expected<std::shared_ptr<const ArucoDictionary>> byName(const std::string& name_or_file);

    [[nodiscard]] const std::string& name() const { return name_; }
    [[nodiscard]] int bits() const { return bits_; }
    [[nodiscard]] int size() const { return static_cast<int>(codes_.size()); }
    [[nodiscard]] int minDistance() const { return min_distance_; }

    // The nearest code to `observed` (row-major, bit (r,c) at position r*bits+c, 1 = white).
    [[nodiscard]] ArucoMatch match(std::uint64_t observed) const;
    // match(observed) where a code lies within `max_hamming` bits of it, else nothing. Where
    // `max_hamming` is within the dictionary's correction power, a word near no code (what most
    // candidate quads show) is told apart from the codes' chunk index in a few hundred
    // comparisons instead of one per code and rotation.
    [[nodiscard]] std::optional<ArucoMatch> matchWithin(std::uint64_t observed, int max_hamming) const;
    // The observed word of code `id` (rotation 0).
    [[nodiscard]] std::uint64_t code(int id) const { return codes_[static_cast<std::size_t>(id)][0]; }

  private:
    std::string name_;
    int bits_ = 0;
    int min_distance_ = 0;
    std::vector<std::array<std::uint64_t, 4>> codes_;
    // The chunk index (multi-index hashing): the word's bits cut into index_distance_ + 1
    // chunks; a word within index_distance_ bits of a code equals it in at least one chunk.
    // Chunk k spans bits [chunk_first_[k], chunk_first_[k + 1]); the (id, rotation) entries,
    // as id * 4 + rotation, whose chunk k has value v are chunk_entries_[k][chunk_starts_[k][v]
    // .. chunk_starts_[k][v + 1]). Empty where a chunk would span more than 16 bits.
    int index_distance_ = -1;
    std::vector<int> chunk_first_;
    std::vector<std::vector<std::uint32_t>> chunk_starts_, chunk_entries_;
    void buildChunkIndex();
};

// Rotates a bits x bits word clockwise by a quarter turn.
[[nodiscard]] std::uint64_t rotateBitsClockwise(std::uint64_t word, int bits);

} // namespace fima::detect
