// Minimal ap_int / ap_uint for C simulation with g++ (Vitis HLS has the real ones and
// compiles the same generated sources without this directory):
//   ap_uint<W>  any width: bit-range access x(hi, lo) / x.range(hi, lo), read and
//               written 64 bits or fewer at a time; arithmetic for W <= 64;
//   ap_int<W>   W <= 64, two's complement: every assignment wraps to W bits, as the
//               hardware register does, so a too narrow accumulator shows in csim.
#pragma once

#include <cstdint>
#include <type_traits>

namespace ap_detail {

constexpr int limbs(int w) { return (w + 63) / 64; }
constexpr uint64_t mask(int bits) { return bits >= 64 ? ~uint64_t(0) : (uint64_t(1) << bits) - 1; }

}  // namespace ap_detail

template <int W>
class ap_uint {
  static_assert(W > 0, "ap_uint: width must be positive");

 public:
  // A bit range [lo, hi] of one word, at most 64 bits wide.
  class range_ref {
   public:
    range_ref(ap_uint& word, int hi, int lo) : w_(word), hi_(hi), lo_(lo) {}
    operator uint64_t() const { return w_.get_bits(hi_, lo_); }
    range_ref& operator=(uint64_t v) {
      w_.set_bits(hi_, lo_, v);
      return *this;
    }
    range_ref& operator=(const range_ref& o) { return *this = static_cast<uint64_t>(o); }

   private:
    ap_uint& w_;
    int hi_, lo_;
  };

  ap_uint() = default;
  template <class T, class = std::enable_if_t<std::is_integral<T>::value>>
  ap_uint(T v) {  // NOLINT: implicit, as ap_uint's
    limb_[0] = static_cast<uint64_t>(v);
    if (std::is_signed<T>::value && v < 0)
      for (int i = 1; i < ap_detail::limbs(W); ++i) limb_[i] = ~uint64_t(0);
    trim();
  }

  uint64_t get_bits(int hi, int lo) const {
    const int n = hi - lo + 1;
    const int i = lo / 64, off = lo % 64;
    uint64_t v = limb_[i] >> off;
    if (off + n > 64) v |= limb_[i + 1] << (64 - off);
    return v & ap_detail::mask(n);
  }
  void set_bits(int hi, int lo, uint64_t v) {
    const int n = hi - lo + 1;
    const int i = lo / 64, off = lo % 64;
    v &= ap_detail::mask(n);
    limb_[i] = (limb_[i] & ~(ap_detail::mask(n) << off)) | (v << off);
    if (off + n > 64) {
      const int spill = off + n - 64;
      limb_[i + 1] = (limb_[i + 1] & ~ap_detail::mask(spill)) | (v >> (64 - off));
    }
  }
  range_ref operator()(int hi, int lo) { return range_ref(*this, hi, lo); }
  range_ref range(int hi, int lo) { return range_ref(*this, hi, lo); }
  uint64_t operator()(int hi, int lo) const { return get_bits(hi, lo); }
  uint64_t range(int hi, int lo) const { return get_bits(hi, lo); }

  template <int X = W, class = std::enable_if_t<(X <= 64)>>
  operator uint64_t() const {
    return limb_[0];
  }
  bool operator==(const ap_uint& o) const {
    for (int i = 0; i < ap_detail::limbs(W); ++i)
      if (limb_[i] != o.limb_[i]) return false;
    return true;
  }
  bool operator!=(const ap_uint& o) const { return !(*this == o); }

 private:
  void trim() {
    for (int i = 1; i < ap_detail::limbs(W); ++i)
      if (i * 64 >= W) limb_[i] = 0;
    limb_[ap_detail::limbs(W) - 1] &= ap_detail::mask(W - 64 * (ap_detail::limbs(W) - 1));
  }
  uint64_t limb_[ap_detail::limbs(W)] = {};
};

template <int W>
class ap_int {
  static_assert(W > 0 && W <= 64, "ap_int: this shim holds 1 to 64 bits");

 public:
  ap_int() = default;
  template <class T, class = std::enable_if_t<std::is_integral<T>::value>>
  ap_int(T v) {  // NOLINT: implicit, wraps to W bits
    assign(static_cast<int64_t>(v));
  }
  operator int64_t() const { return v_; }
  template <class T>
  ap_int& operator+=(T x) {
    assign(static_cast<int64_t>(static_cast<uint64_t>(v_) + static_cast<uint64_t>(static_cast<int64_t>(x))));
    return *this;
  }

 private:
  void assign(int64_t x) {
    if (W == 64) {
      v_ = x;
      return;
    }
    const uint64_t u = static_cast<uint64_t>(x) & ap_detail::mask(W);
    const uint64_t sign = uint64_t(1) << (W - 1);
    v_ = static_cast<int64_t>((u ^ sign) - sign);  // sign-extend from W bits
  }
  int64_t v_ = 0;
};
