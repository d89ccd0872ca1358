// Which registered payloads a pair of ArUco ids points to: the store's registry indexed by id pair
// is the detector's own registry (core/detect/dah/marker_registry.hpp), so an index built from the
// store can be handed to the detector (DetectorOptions::registry) as it is.
// Thread-safety: a value; const methods are reentrant.
#pragma once

#include "core/detect/dah/marker_registry.hpp"

namespace fima::server {

using IdPair = detect::IdPair;
using IdPairCollision = detect::IdPairCollision;
using MarkerIdIndex = detect::MarkerRegistry;

} // namespace fima::server
