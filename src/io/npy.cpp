#include "io/npy.h"

#include <cmath>
#include <cstring>
#include <type_traits>
#include <sstream>

#include "util/error.h"
#include "util/fs.h"

namespace sq {

namespace {

template <class T>
NpyArray make(const std::string& descr, const std::vector<T>& v, std::vector<int64_t> shape) {
  NpyArray a;
  a.descr = descr;
  a.shape = std::move(shape);
  SQ_CHECK(a.numel() == static_cast<int64_t>(v.size()), "npy: " << v.size() << " values for shape of " << a.numel());
  a.bytes.assign(reinterpret_cast<const char*>(v.data()), v.size() * sizeof(T));
  return a;
}

int item_size(const std::string& descr) {
  if (descr == "<i8" || descr == "<f8") return 8;
  if (descr == "<f4" || descr == "<i4") return 4;
  if (descr == "|i1" || descr == "|u1") return 1;
  SQ_FAIL("npy: dtype '" << descr << "' is not supported; allowed: <i8, <i4, |i1, |u1, <f4, <f8");
}

// A float element as Out: an integral Out takes only whole values inside int64.
template <class Out>
Out from_float(double v, const NpyArray& a, int64_t i) {
  if constexpr (std::is_integral_v<Out>) {
    SQ_CHECK(std::isfinite(v) && v == std::floor(v) && std::abs(v) < 9.2e18,
             "'" << a.source << "': element " << i << " (" << v << ") of this " << a.descr << " array is not an integer");
  }
  return static_cast<Out>(v);
}

template <class Out>
std::vector<Out> convert(const NpyArray& a) {
  const int64_t n = a.numel();
  std::vector<Out> out(n);
  const char* p = a.bytes.data();
  for (int64_t i = 0; i < n; ++i) {
    if (a.descr == "<i8") { int64_t v; std::memcpy(&v, p + 8 * i, 8); out[i] = static_cast<Out>(v); }
    else if (a.descr == "<i4") { int32_t v; std::memcpy(&v, p + 4 * i, 4); out[i] = static_cast<Out>(v); }
    else if (a.descr == "|i1") out[i] = static_cast<Out>(static_cast<int8_t>(p[i]));
    else if (a.descr == "|u1") out[i] = static_cast<Out>(static_cast<uint8_t>(p[i]));
    else if (a.descr == "<f4") { float v; std::memcpy(&v, p + 4 * i, 4); out[i] = from_float<Out>(v, a, i); }
    else if (a.descr == "<f8") { double v; std::memcpy(&v, p + 8 * i, 8); out[i] = from_float<Out>(v, a, i); }
    else item_size(a.descr);  // throws naming the dtype
  }
  return out;
}

// The text of 'key': <open>text<close> in the header dict ("?" when absent or unclosed).
std::string header_field(const std::string& header, const std::string& key, char open, char close) {
  size_t p = header.find("'" + key + "':");
  if (p == std::string::npos) return "?";
  p = header.find_first_not_of(' ', p + key.size() + 3);
  if (p == std::string::npos || header[p] != open) return "?";
  const size_t end = header.find(close, p + 1);
  if (end == std::string::npos) return "?";
  return header.substr(p + 1, end - p - 1);
}

}  // namespace

int64_t NpyArray::numel() const {
  int64_t n = 1;
  for (int64_t d : shape) n *= d;
  return n;
}

NpyArray npy_int64(const std::vector<int64_t>& v, std::vector<int64_t> shape) { return make("<i8", v, std::move(shape)); }

NpyArray npy_int8(const std::vector<int64_t>& v, std::vector<int64_t> shape) {
  std::vector<int8_t> b(v.size());
  for (size_t i = 0; i < v.size(); ++i) {
    SQ_CHECK(v[i] >= -128 && v[i] <= 127, "npy: " << v[i] << " does not fit int8");
    b[i] = static_cast<int8_t>(v[i]);
  }
  return make("|i1", b, std::move(shape));
}

NpyArray npy_uint8(const std::vector<uint8_t>& v, std::vector<int64_t> shape) { return make("|u1", v, std::move(shape)); }
NpyArray npy_float32(const std::vector<float>& v, std::vector<int64_t> shape) { return make("<f4", v, std::move(shape)); }
NpyArray npy_float64(const std::vector<double>& v, std::vector<int64_t> shape) { return make("<f8", v, std::move(shape)); }

std::string npy_serialize(const NpyArray& a) {
  std::ostringstream dict;
  dict << "{'descr': '" << a.descr << "', 'fortran_order': False, 'shape': (";
  for (size_t i = 0; i < a.shape.size(); ++i) dict << a.shape[i] << (a.shape.size() == 1 ? "," : i + 1 < a.shape.size() ? ", " : "");
  dict << "), }";
  std::string header = dict.str();
  // Magic (6) + version (2) + length (2) + header, padded with spaces to 64 bytes, '\n' last.
  const size_t total = (10 + header.size() + 1 + 63) / 64 * 64;
  header.append(total - 10 - header.size() - 1, ' ');
  header.push_back('\n');
  std::string out("\x93NUMPY\x01\x00", 8);
  out.push_back(static_cast<char>(header.size() & 0xff));
  out.push_back(static_cast<char>(header.size() >> 8));
  return out + header + a.bytes;
}

NpyArray parse_npy(const std::string& s, const std::string& path) {
  SQ_CHECK(s.size() >= 10 && s.compare(0, 6, "\x93NUMPY") == 0, "'" << path << "' is not a NumPy .npy file");
  SQ_CHECK(s[6] == 1, "'" << path << "': .npy version " << int(s[6]) << " is not supported (1.0 only)");
  const size_t hlen = static_cast<uint8_t>(s[8]) | (static_cast<size_t>(static_cast<uint8_t>(s[9])) << 8);
  SQ_CHECK(s.size() >= 10 + hlen, "'" << path << "': truncated .npy header");
  const std::string header = s.substr(10, hlen);
  NpyArray a;
  a.source = path;
  a.descr = header_field(header, "descr", '\'', '\'');
  SQ_CHECK(a.descr != "?", "'" << path << "': no descr in the header");
  int64_t item = 0;
  try {
    item = item_size(a.descr);
  } catch (const Error& e) {
    SQ_FAIL("'" << path << "': " << e.what());
  }
  SQ_CHECK(header.find("'fortran_order': False") != std::string::npos, "'" << path << "': Fortran order is not supported");
  const std::string shape = header_field(header, "shape", '(', ')');
  SQ_CHECK(header.find("'shape'") != std::string::npos && shape != "?", "'" << path << "': no shape in the header");
  // Dimensions: non-negative integers whose product (times the item size) is the data
  // size, checked without overflow before anything is allocated for them.
  const int64_t data_bytes = static_cast<int64_t>(s.size() - 10 - hlen);
  int64_t numel = 1;
  std::stringstream dims(shape);
  for (std::string d; std::getline(dims, d, ',');) {
    const size_t first = d.find_first_not_of(' ');
    if (first == std::string::npos) continue;
    const size_t last = d.find_last_not_of(' ');
    const std::string digits = d.substr(first, last - first + 1);
    SQ_CHECK(digits.size() <= 18 && digits.find_first_not_of("0123456789") == std::string::npos,
             "'" << path << "': shape entry '" << digits << "' is not a non-negative integer");
    const int64_t dim = std::stoll(digits);
    SQ_CHECK(dim == 0 || numel <= data_bytes / item / dim,
             "'" << path << "': shape (" << shape << ") needs more data than the file's " << data_bytes << " bytes");
    numel *= dim;
    a.shape.push_back(dim);
  }
  a.bytes = s.substr(10 + hlen);
  SQ_CHECK(static_cast<int64_t>(a.bytes.size()) == numel * item,
           "'" << path << "': " << a.bytes.size() << " data bytes for shape of " << numel << " x " << item);
  return a;
}

NpyArray read_npy(const std::string& path) { return parse_npy(read_text_file(path), path); }

std::vector<int64_t> npy_as_int64(const NpyArray& a) { return convert<int64_t>(a); }
std::vector<double> npy_as_double(const NpyArray& a) { return convert<double>(a); }

}  // namespace sq
