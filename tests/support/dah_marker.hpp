// The DAH pattern of `payload` with every other request field at its default (50 mm, K = 2023):
// what most detector tests print. A payload the generator refuses throws (std::bad_variant_access).
#pragma once

#include <string>

#include "core/marker/marker.hpp"

namespace fima::test {

inline marker::Marker dahMarker(const std::string& payload) {
    marker::MarkerRequest r;
    r.payload = payload;
    return marker::buildMarker(r).value();
}

} // namespace fima::test
