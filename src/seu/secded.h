// SECDED (single error correction, double error detection): the extended Hamming code
// that block-RAM ECC uses (Xilinx RAMB36E2: 64 data + 8 check bits per word). Data bits
// sit at the codeword positions 1..n that are not powers of two, check bit j at 2^j
// holds the parity of the positions with bit j set, and one more bit the parity of
// the whole codeword. Decoding recomputes the syndrome s (the XOR of the positions of
// the set bits) and the overall parity p:
//   s = 0, p = 0   no error;
//   p = 1          one error at position s (s = 0: the overall parity bit): corrected;
//   s != 0, p = 0  two errors: detected, not corrected (the data is passed on as read);
// three or more errors may be "corrected" into wrong data, silently, as in hardware.
#pragma once

#include <cstdint>
#include <vector>

namespace sq {

enum class EccStatus { Clean, Corrected, Detected };

// A codeword: the data bits and the check bits (bit r: the overall parity).
struct EccWord {
  uint64_t data = 0;
  uint32_t check = 0;
};

class SecdedCode {
 public:
  explicit SecdedCode(int data_bits);  // 1..64
  int data_bits() const { return data_bits_; }
  int check_bits() const { return hamming_bits_ + 1; }  // r Hamming bits + overall parity
  int codeword_bits() const { return data_bits_ + check_bits(); }

  EccWord encode(uint64_t data) const;
  // Flips codeword bit i: 0..data_bits-1 are the data bits, then the check bits.
  static void flip(EccWord& w, int bit, int data_bits);
  void flip(EccWord& w, int bit) const { flip(w, bit, data_bits_); }
  // The data as the decoder delivers it, and what it found.
  uint64_t decode(const EccWord& w, EccStatus* status) const;

 private:
  uint32_t syndrome_of_data(uint64_t data) const;  // XOR of the positions of set data bits
  int data_bits_, hamming_bits_;
  int position_[64];  // codeword position of data bit k
};

// Check bits (Hamming + overall parity) SECDED adds to d data bits.
int secded_check_bits(int data_bits);

// A memory word under ECC is cut into chunks of at most 64 data bits, each its own
// SECDED codeword (as block-RAM ECC protects 64-bit words): their data bits in order.
constexpr int kEccChunkBits = 64;
std::vector<int> ecc_chunks(int64_t word_bits);

}  // namespace sq
