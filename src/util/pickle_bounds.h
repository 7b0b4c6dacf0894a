// Before libtorch's TorchScript unpickler reads a checkpoint's pickles: a walk over the
// opcodes that checks every claimed length (strings, bytes, longs, frames) against the
// bytes that follow. libtorch allocates a claimed length before reading it, so a few
// bytes from elsewhere could otherwise ask for gigabytes.
#pragma once

#include <cstddef>
#include <cstdint>
#include <string>

namespace sq {

// Throws naming `where` and the offset at an unknown opcode, a length past the end, or a
// pickle without STOP.
void check_pickle_bounds(const uint8_t* data, size_t size, const std::string& where);

}  // namespace sq
