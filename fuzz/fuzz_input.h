// Where an input lands: every parser here reads files.
#pragma once

#include <cstddef>
#include <cstdint>
#include <string>

namespace sq::fuzz {

// A folder of this process in /dev/shm (or the temp dir), removed at exit.
const std::string& scratch_dir();
// Writes the bytes to scratch_dir()/name and returns the path.
std::string write_input(const std::string& name, const uint8_t* data, size_t size);

}  // namespace sq::fuzz
