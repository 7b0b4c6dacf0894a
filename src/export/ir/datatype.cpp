#include "export/ir/datatype.h"

#include <algorithm>

#include "util/error.h"

namespace sq {

int64_t IntType::min() const {
  if (bipolar) return -1;
  return is_signed ? -(int64_t{1} << (bits - 1)) : 0;
}

int64_t IntType::max() const {
  if (bipolar) return 1;
  return is_signed ? (int64_t{1} << (bits - 1)) - 1 : (int64_t{1} << bits) - 1;
}

std::string IntType::name() const {
  if (bipolar) return "BIPOLAR";
  return (is_signed ? "INT" : "UINT") + std::to_string(bits);
}

IntType IntType::for_range(int64_t lo, int64_t hi) {
  SQ_CHECK(lo <= hi, "datatype: empty range [" << lo << ", " << hi << "]");
  IntType t;
  t.is_signed = lo < 0;
  for (t.bits = 1; t.bits < 63; ++t.bits)
    if (t.holds(lo) && t.holds(hi)) return t;
  SQ_FAIL("datatype: [" << lo << ", " << hi << "] needs more than 62 bits");
}

IntType IntType::of_codes(int bits, bool is_signed) {
  IntType t;
  t.is_signed = is_signed;
  t.bits = bits;
  return t;
}

IntType IntType::bipolar_type() {
  IntType t;
  t.is_signed = true;
  t.bits = 2;
  t.bipolar = true;
  return t;
}

IntType IntType::parse(const std::string& name) {
  if (name == "BIPOLAR") return bipolar_type();
  const bool is_unsigned = name.rfind("UINT", 0) == 0;
  const size_t digits = is_unsigned ? 4 : name.rfind("INT", 0) == 0 ? 3 : std::string::npos;
  int bits = 0;
  if (digits != std::string::npos && name.size() > digits && name.size() <= digits + 2 &&
      name.find_first_not_of("0123456789", digits) == std::string::npos)
    bits = std::stoi(name.substr(digits));
  SQ_CHECK(bits >= 1 && bits <= 62, "datatype '" << name << "' is not a datatype; allowed: INT<b>, UINT<b> (b 1..62), BIPOLAR");
  return of_codes(bits, !is_unsigned);
}

IntType add_type(const IntType& a, const IntType& b) { return IntType::for_range(a.min() + b.min(), a.max() + b.max()); }

AccRange accumulator_range(const std::vector<int64_t>& weights, const IntType& input) {
  AccRange r;
  for (int64_t w : weights) {
    const int64_t at_min = w * input.min(), at_max = w * input.max();
    r.lo += std::min(at_min, at_max);
    r.hi += std::max(at_min, at_max);
  }
  return r;
}

IntType accumulator_type(const std::vector<std::vector<int64_t>>& weights, const IntType& input) {
  int64_t lo = 0, hi = 0;
  for (const auto& w : weights) {
    const AccRange r = accumulator_range(w, input);
    lo = std::min(lo, r.lo);
    hi = std::max(hi, r.hi);
  }
  return IntType::for_range(lo, hi);
}

}  // namespace sq
