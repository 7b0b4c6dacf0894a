// Minimal ap_int / ap_uint for C simulation with g++ (Vitis HLS has the real ones and
// compiles the same generated sources without this directory):
//   ap_uint<W>  any width up to AP_INT_MAX_W (1024 unless defined before this header,
//               as Xilinx's): bit-range access x(hi, lo) / x.range(hi, lo), read and
//               written 64 bits or fewer at a time; arithmetic for W <= 64; built from
//               an integer or a hex string ("0x...", 16);
//   ap_int<W>   W <= 64, two's complement: every assignment wraps to W bits, as the
//               hardware register does, so a too narrow accumulator shows in csim.
// Constructors are constexpr, so that a unit's static const ROMs are constant-
// initialized (g++ would otherwise emit and optimize one initializer call per word).
// Like Xilinx's headers compiled without NDEBUG (Vitis csim), a bit range outside the
// word or a malformed literal stops the simulation.
#pragma once

#include <cassert>
#include <cstdint>
#include <type_traits>

#ifndef AP_INT_MAX_W
#define AP_INT_MAX_W 1024
#endif

namespace ap_detail {

constexpr int limbs(int w) { return (w + 63) / 64; }
constexpr uint64_t mask(int bits) { return bits >= 64 ? ~uint64_t(0) : (uint64_t(1) << bits) - 1; }

}  // namespace ap_detail

template <int W>
class ap_uint {
  static_assert(W > 0, "ap_uint: width must be positive");
  static_assert(W <= AP_INT_MAX_W, "ap_uint: wider than AP_INT_MAX_W; define it before including ap_int.h");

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
  constexpr ap_uint(T v) {  // NOLINT: implicit, as ap_uint's
    limb_[0] = static_cast<uint64_t>(v);
    if (std::is_signed<T>::value && v < 0)
      for (int i = 1; i < ap_detail::limbs(W); ++i) limb_[i] = ~uint64_t(0);
    trim();
  }
  // A hex literal, most significant digit first, "0x" optional (radix 16 only).
  constexpr ap_uint(const char* s, signed char radix) {
    assert(radix == 16 && "shim ap_uint: only hex string literals");
    if (s[0] == '0' && (s[1] == 'x' || s[1] == 'X')) s += 2;
    int n = 0;
    while (s[n]) ++n;
    for (int i = 0; i < n; ++i) {
      const char c = s[n - 1 - i];
      const int d = c >= '0' && c <= '9' ? c - '0' : c >= 'a' && c <= 'f' ? c - 'a' + 10 : c >= 'A' && c <= 'F' ? c - 'A' + 10 : -1;
      assert(d >= 0 && "shim ap_uint: not a hex digit");
      assert((d == 0 || 4 * i < W) && "shim ap_uint: literal wider than the type");
      if (d > 0) limb_[(4 * i) / 64] |= uint64_t(d) << ((4 * i) % 64);
    }
    trim();
  }

  uint64_t get_bits(int hi, int lo) const {
    check_range(hi, lo);
    const int n = hi - lo + 1;
    const int i = lo / 64, off = lo % 64;
    uint64_t v = limb_[i] >> off;
    if (off + n > 64) v |= limb_[i + 1] << (64 - off);
    return v & ap_detail::mask(n);
  }
  void set_bits(int hi, int lo, uint64_t v) {
    check_range(hi, lo);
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
  static void check_range(int hi, int lo) {
    assert(lo >= 0 && lo <= hi && hi < W && "ap_uint: bit range outside the word");
    assert(hi - lo < 64 && "shim ap_uint: a range is read or written 64 bits at a time");
    (void)hi, (void)lo;
  }
  constexpr void trim() {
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
  constexpr ap_int(T v) {  // NOLINT: implicit, wraps to W bits
    assign(static_cast<int64_t>(v));
  }
  operator int64_t() const { return v_; }
  template <class T>
  ap_int& operator+=(T x) {
    assign(static_cast<int64_t>(static_cast<uint64_t>(v_) + static_cast<uint64_t>(static_cast<int64_t>(x))));
    return *this;
  }

 private:
  constexpr void assign(int64_t x) {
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
