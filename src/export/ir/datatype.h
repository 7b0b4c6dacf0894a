// Integer datatypes of the exported dataflow graph, named as FINN's DataType:
// INT<b> (two's complement), UINT<b>, BIPOLAR (+-1, binarized weights).
// Every tensor of the integer graph gets the smallest type that holds all the values
// it can take; accumulators get theirs from the exact bound of their dot products.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

namespace sq {

struct IntType {
  bool is_signed = true;
  int bits = 8;
  bool bipolar = false;  // {-1, +1}: stored as INT2, named BIPOLAR

  int64_t min() const;
  int64_t max() const;
  std::string name() const;  // "INT3", "UINT4", "BIPOLAR"
  bool holds(int64_t v) const { return v >= min() && v <= max(); }

  // The smallest INT/UINT type containing [lo, hi] (UINT when lo >= 0).
  static IntType for_range(int64_t lo, int64_t hi);
  // The codes of a b-bit quantizer (a narrow signed range still needs b bits).
  static IntType of_codes(int bits, bool is_signed);
  static IntType bipolar_type();
  // "INT3", "UINT4", "BIPOLAR"; errors name the text and what is allowed.
  static IntType parse(const std::string& name);
};

// The type of a + b for a in `a`, b in `b` (an integer residual add).
IntType add_type(const IntType& a, const IntType& b);

// Range of one output channel's accumulator sum_i w_i x_i over inputs x_i in `input`:
// positive weights reach their extremes at the input's max, negative ones at its min.
struct AccRange {
  int64_t lo = 0, hi = 0;
};
AccRange accumulator_range(const std::vector<int64_t>& weights, const IntType& input);
// The type of the accumulators of all channels (weights: [C][K] codes).
IntType accumulator_type(const std::vector<std::vector<int64_t>>& weights, const IntType& input);

}  // namespace sq
