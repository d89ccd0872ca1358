// Image files made byte by byte for the tests of what decodes outside images: a JPEG that declares
// any size in a few hundred bytes (core/common/image_decode.hpp refuses the large ones).
#pragma once

#include <cstdint>
#include <vector>

namespace fima::testing {

using Bytes = std::vector<std::uint8_t>;

inline void be16(Bytes& b, unsigned v) {
    b.push_back(static_cast<std::uint8_t>(v >> 8));
    b.push_back(static_cast<std::uint8_t>(v));
}

// A baseline JPEG whose frame header declares `width` x `height` grey pixels, with a scan of a
// few bytes: libjpeg "decodes" it, filling what is missing with grey.
inline Bytes declaredJpeg(unsigned width, unsigned height) {
    Bytes b{0xFF, 0xD8};
    const auto segment = [&](std::uint8_t marker, const Bytes& data) {
        b.push_back(0xFF);
        b.push_back(marker);
        be16(b, static_cast<unsigned>(data.size() + 2));
        b.insert(b.end(), data.begin(), data.end());
    };
    Bytes dqt{0x00};
    dqt.insert(dqt.end(), 64, 1);
    segment(0xDB, dqt);
    Bytes sof{8};
    be16(sof, height);
    be16(sof, width);
    sof.insert(sof.end(), {1, 1, 0x11, 0});
    segment(0xC0, sof);
    Bytes dht{0x00, 1};
    dht.insert(dht.end(), 15, 0);
    dht.push_back(0);
    dht.push_back(0x10);
    dht.push_back(1);
    dht.insert(dht.end(), 15, 0);
    dht.push_back(0);
    segment(0xC4, dht);
    segment(0xDA, {1, 1, 0, 0, 0x3F, 0});
    b.insert(b.end(), 100, 0);
    b.insert(b.end(), {0xFF, 0xD9});
    return b;
}

} // namespace fima::testing
