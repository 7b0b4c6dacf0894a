// NumPy .npy files (format 1.0, little endian, C order): how the integer graph's arrays
// reach Python tools (numpy.load) and come back.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

namespace sq {

struct NpyArray {
  std::string descr;  // "<i8", "|i1", "|u1", "<f4", "<f8"
  std::vector<int64_t> shape;
  std::string bytes;  // raw data, C order
  std::string source = "npy";  // the file it was read from, for errors
  int64_t numel() const;
};

NpyArray npy_int64(const std::vector<int64_t>& v, std::vector<int64_t> shape);
NpyArray npy_int8(const std::vector<int64_t>& v, std::vector<int64_t> shape);  // values must fit
NpyArray npy_uint8(const std::vector<uint8_t>& v, std::vector<int64_t> shape);
NpyArray npy_float32(const std::vector<float>& v, std::vector<int64_t> shape);
NpyArray npy_float64(const std::vector<double>& v, std::vector<int64_t> shape);

std::string npy_serialize(const NpyArray& a);
// Reads an .npy file; errors name the file and what is wrong with it.
NpyArray read_npy(const std::string& path);
// The same from the file's bytes (`path` names it in errors).
NpyArray parse_npy(const std::string& bytes, const std::string& path);

// The values of an array as int64 / float64 (any of the descrs above).
std::vector<int64_t> npy_as_int64(const NpyArray& a);
std::vector<double> npy_as_double(const NpyArray& a);

}  // namespace sq
