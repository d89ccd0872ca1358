// Little-endian byte writing and bounds-checked reading for the binary stream (docs/protocol.md).
// A ByteReader never reads past its span: every get returns false (and leaves the reader failed)
// when the bytes run out.
// Thread-safety: value types; thread-bound while in use.
#pragma once

#include <bit>
#include <cstddef>
#include <cstdint>
#include <span>
#include <string>
#include <string_view>
#include <vector>

namespace fima::protocol::stream {

class ByteWriter {
  public:
    explicit ByteWriter(std::vector<std::uint8_t>& out) : out_(out) {}
    void u8(std::uint8_t v) { out_.push_back(v); }
    void u16(std::uint16_t v) { le(v, 2); }
    void u32(std::uint32_t v) { le(v, 4); }
    void u64(std::uint64_t v) { le(v, 8); }
    void i32(std::int32_t v) { u32(static_cast<std::uint32_t>(v)); }
    void f64(double v) { u64(std::bit_cast<std::uint64_t>(v)); }
    void bytes(std::string_view s) { out_.insert(out_.end(), s.begin(), s.end()); }

  private:
    void le(std::uint64_t v, int n) {
        for (int i = 0; i < n; ++i)
            out_.push_back(static_cast<std::uint8_t>((v >> (8 * i)) & 0xFFU));
    }
    std::vector<std::uint8_t>& out_;
};

class ByteReader {
  public:
    explicit ByteReader(std::span<const std::uint8_t> in) : in_(in) {}
    [[nodiscard]] bool u8(std::uint8_t& v) {
        std::uint64_t x = 0;
        if (!le(x, 1)) return false;
        v = static_cast<std::uint8_t>(x);
        return true;
    }
    [[nodiscard]] bool u16(std::uint16_t& v) {
        std::uint64_t x = 0;
        if (!le(x, 2)) return false;
        v = static_cast<std::uint16_t>(x);
        return true;
    }
    [[nodiscard]] bool u32(std::uint32_t& v) {
        std::uint64_t x = 0;
        if (!le(x, 4)) return false;
        v = static_cast<std::uint32_t>(x);
        return true;
    }
    [[nodiscard]] bool u64(std::uint64_t& v) { return le(v, 8); }
    [[nodiscard]] bool i32(std::int32_t& v) {
        std::uint32_t x = 0;
        if (!u32(x)) return false;
        v = static_cast<std::int32_t>(x);
        return true;
    }
    [[nodiscard]] bool f64(double& v) {
        std::uint64_t x = 0;
        if (!le(x, 8)) return false;
        v = std::bit_cast<double>(x);
        return true;
    }
    [[nodiscard]] bool bytes(std::size_t n, std::string& out) {
        if (failed_ || in_.size() - at_ < n) return fail();
        out.assign(reinterpret_cast<const char*>(in_.data() + at_), n);
        at_ += n;
        return true;
    }
    [[nodiscard]] std::size_t remaining() const { return in_.size() - at_; }

  private:
    bool fail() {
        failed_ = true;
        return false;
    }
    bool le(std::uint64_t& v, std::size_t n) {
        if (failed_ || in_.size() - at_ < n) return fail();
        v = 0;
        for (std::size_t i = 0; i < n; ++i)
            v |= static_cast<std::uint64_t>(in_[at_ + i]) << (8 * i);
        at_ += n;
        return true;
    }
    std::span<const std::uint8_t> in_;
    std::size_t at_ = 0;
    bool failed_ = false;
};

} // namespace fima::protocol::stream
