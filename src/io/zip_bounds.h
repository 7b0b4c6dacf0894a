// Before libtorch's zip reader (miniz) opens a .pt archive: its central directory is read
// here and every entry's claimed size checked against the bytes the file holds. miniz
// allocates an entry's claimed uncompressed size before extracting it, so an archive
// from elsewhere could otherwise claim terabytes in a few bytes.
#pragma once

#include <iosfwd>
#include <string>

namespace sq {

// Throws naming the file and the entry when an entry is stored with a size that differs
// from its data, is compressed with more than deflate's maximum ratio (1032:1), uses
// another method, or lies outside the file. A file without a zip directory is left to
// the archive reader's own error.
void check_zip_bounds(const std::string& path);
// The same for an archive read from a stream (e.g. held in memory); `name` names it.
void check_zip_bounds(std::istream& in, const std::string& name);

}  // namespace sq
