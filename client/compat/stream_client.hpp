// The client's header at its 0.1 path (<fima/protocol/stream_client.hpp>), installed by
// libfima-client-dev for code written against that version. New code includes
// "client/stream_client.hpp" (docs/protocol.md §8); this one will go with the next SOVERSION.
#pragma once

#include "client/stream_client.hpp"
