#include "io/zip_bounds.h"

#include <algorithm>
#include <cstdint>
#include <fstream>
#include <vector>

#include "util/error.h"

namespace sq {

namespace {

uint64_t le(const uint8_t* p, int n) {
  uint64_t v = 0;
  for (int k = n - 1; k >= 0; --k) v = (v << 8) | p[k];
  return v;
}

std::vector<uint8_t> read_at(std::istream& in, uint64_t offset, uint64_t n) {
  std::vector<uint8_t> b(n);
  in.clear();
  in.seekg(static_cast<std::streamoff>(offset));
  in.read(reinterpret_cast<char*>(b.data()), static_cast<std::streamsize>(n));
  return in ? b : std::vector<uint8_t>();
}

constexpr uint32_t kEndOfDirectory = 0x06054b50, kZip64End = 0x06064b50, kZip64Locator = 0x07064b50,
                   kDirectoryEntry = 0x02014b50;
constexpr uint64_t kMax32 = 0xffffffffu;
constexpr uint64_t kDeflateMaxRatio = 1032;

}  // namespace

void check_zip_bounds(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) return;  // the reader names a missing file
  check_zip_bounds(in, path);
}

void check_zip_bounds(std::istream& in, const std::string& path) {
  in.seekg(0, std::ios::end);
  if (!in) return;
  const uint64_t file_size = static_cast<uint64_t>(in.tellg());
  if (file_size < 22) return;
  // The end-of-directory record: in the last 22 + 65535 (comment) bytes.
  const uint64_t tail_size = std::min<uint64_t>(file_size, 22 + 65535);
  const std::vector<uint8_t> tail = read_at(in, file_size - tail_size, tail_size);
  if (tail.empty()) return;
  int64_t eocd = -1;
  for (int64_t i = static_cast<int64_t>(tail.size()) - 22; i >= 0; --i)
    if (le(&tail[i], 4) == kEndOfDirectory) {
      eocd = i;
      break;
    }
  if (eocd < 0) return;  // not a zip: the archive reader says so
  const uint64_t eocd_at = file_size - tail_size + eocd;
  uint64_t entries = le(&tail[eocd + 10], 2), dir_size = le(&tail[eocd + 12], 4), dir_at = le(&tail[eocd + 16], 4);
  if (entries == 0xffff || dir_size == kMax32 || dir_at == kMax32) {
    // Zip64: the locator just before the end record points at the zip64 end record.
    SQ_CHECK(eocd_at >= 20, "'" << path << "': zip64 archive without its locator");
    const auto loc = read_at(in, eocd_at - 20, 20);
    SQ_CHECK(!loc.empty() && le(&loc[0], 4) == kZip64Locator, "'" << path << "': zip64 archive without its locator");
    const uint64_t end64_at = le(&loc[8], 8);
    SQ_CHECK(end64_at <= file_size - 56, "'" << path << "': zip64 end record outside the file");
    const auto end64 = read_at(in, end64_at, 56);
    SQ_CHECK(!end64.empty() && le(&end64[0], 4) == kZip64End, "'" << path << "': bad zip64 end record");
    entries = le(&end64[32], 8);
    dir_size = le(&end64[40], 8);
    dir_at = le(&end64[48], 8);
  }
  SQ_CHECK(dir_at <= file_size && dir_size <= file_size - dir_at,
           "'" << path << "': the zip directory (" << dir_size << " bytes at " << dir_at << ") lies outside the file's "
               << file_size << " bytes");
  const std::vector<uint8_t> dir = read_at(in, dir_at, dir_size);
  SQ_CHECK(dir.size() == dir_size, "'" << path << "': cannot read the zip directory");
  size_t p = 0;
  for (uint64_t e = 0; e < entries; ++e) {
    SQ_CHECK(p + 46 <= dir.size() && le(&dir[p], 4) == kDirectoryEntry,
             "'" << path << "': zip directory entry " << e << " of " << entries << " is malformed");
    const uint64_t method = le(&dir[p + 10], 2), name_len = le(&dir[p + 28], 2), extra_len = le(&dir[p + 30], 2),
                   comment_len = le(&dir[p + 32], 2);
    uint64_t packed = le(&dir[p + 20], 4), size = le(&dir[p + 24], 4), local_at = le(&dir[p + 42], 4);
    SQ_CHECK(p + 46 + name_len + extra_len + comment_len <= dir.size(),
             "'" << path << "': zip directory entry " << e << " runs past the directory");
    const std::string name(reinterpret_cast<const char*>(&dir[p + 46]), name_len);
    // Zip64 sizes: in the extra field 0x0001, in this order, for the fields at 0xffffffff.
    for (size_t x = p + 46 + name_len; x + 4 <= p + 46 + name_len + extra_len;) {
      const uint64_t id = le(&dir[x], 2), len = le(&dir[x + 2], 2);
      const size_t body = x + 4;
      if (body + len > p + 46 + name_len + extra_len) break;
      if (id == 1) {
        size_t f = body;
        for (uint64_t* field : {&size, &packed, &local_at})
          if (*field == kMax32 && f + 8 <= body + len) {
            *field = le(&dir[f], 8);
            f += 8;
          }
      }
      x = body + len;
    }
    const std::string entry = "'" + path + "': zip entry '" + name.substr(0, 100) + "'";
    SQ_CHECK(method == 0 || method == 8, entry << " uses compression method " << method << " (allowed: stored, deflate)");
    SQ_CHECK(local_at <= file_size && packed <= file_size - local_at,
             entry << " (" << packed << " bytes at " << local_at << ") lies outside the file's " << file_size << " bytes");
    SQ_CHECK(method != 0 || size == packed,
             entry << " is stored uncompressed but claims " << size << " bytes for its " << packed << ": refused");
    SQ_CHECK(method != 8 || size <= kDeflateMaxRatio * packed + 1024,
             entry << " claims " << size << " bytes from " << packed << " compressed, more than deflate can give: refused");
    p += 46 + name_len + extra_len + comment_len;
  }
}

}  // namespace sq
