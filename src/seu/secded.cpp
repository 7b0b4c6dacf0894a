#include "seu/secded.h"

#include <bitset>

#include "util/error.h"

namespace sq {

int secded_check_bits(int data_bits) {
  int r = 0;
  while ((1 << r) < data_bits + r + 1) ++r;
  return r + 1;
}

std::vector<int> ecc_chunks(int64_t word_bits) {
  std::vector<int> chunks;
  for (int64_t left = word_bits; left > 0; left -= kEccChunkBits)
    chunks.push_back(static_cast<int>(left < kEccChunkBits ? left : kEccChunkBits));
  return chunks;
}

SecdedCode::SecdedCode(int data_bits) : data_bits_(data_bits) {
  SQ_CHECK(data_bits >= 1 && data_bits <= 64, "SECDED: " << data_bits << " data bits (allowed 1..64)");
  hamming_bits_ = secded_check_bits(data_bits) - 1;
  int pos = 1;
  for (int k = 0; k < data_bits; ++k) {
    ++pos;
    while ((pos & (pos - 1)) == 0) ++pos;  // skip the powers of two: check positions
    position_[k] = pos;
  }
}

uint32_t SecdedCode::syndrome_of_data(uint64_t data) const {
  uint32_t s = 0;
  for (int k = 0; k < data_bits_; ++k)
    if ((data >> k) & 1) s ^= static_cast<uint32_t>(position_[k]);
  return s;
}

EccWord SecdedCode::encode(uint64_t data) const {
  EccWord w;
  w.data = data_bits_ == 64 ? data : data & ((uint64_t{1} << data_bits_) - 1);
  w.check = syndrome_of_data(w.data);  // check bit j = parity of the positions with bit j set
  const int ones = static_cast<int>(std::bitset<64>(w.data).count() + std::bitset<32>(w.check).count());
  if (ones & 1) w.check |= 1u << hamming_bits_;  // overall parity: an even codeword
  return w;
}

void SecdedCode::flip(EccWord& w, int bit, int data_bits) {
  if (bit < data_bits)
    w.data ^= uint64_t{1} << bit;
  else
    w.check ^= 1u << (bit - data_bits);
}

uint64_t SecdedCode::decode(const EccWord& w, EccStatus* status) const {
  const uint32_t hamming_mask = (1u << hamming_bits_) - 1;
  const uint32_t s = syndrome_of_data(w.data) ^ (w.check & hamming_mask);
  const bool odd = (std::bitset<64>(w.data).count() + std::bitset<32>(w.check).count()) & 1;
  uint64_t data = w.data;
  EccStatus st = EccStatus::Clean;
  if (odd) {
    st = EccStatus::Corrected;  // one error (or an odd number): at position s
    for (int k = 0; k < data_bits_ && s != 0; ++k)
      if (static_cast<uint32_t>(position_[k]) == s) data ^= uint64_t{1} << k;
    // s a power of two: a check bit; s = 0: the overall parity bit; s past the code:
    // three or more errors, which hardware cannot tell from one (data passed on).
  } else if (s != 0) {
    st = EccStatus::Detected;
  }
  if (status) *status = st;
  return data;
}

}  // namespace sq
