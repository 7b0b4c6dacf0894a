#include <gtest/gtest.h>

#include "seu/secded.h"
#include "support/test_support.h"

namespace {

using sq::test::error_of;

using sq::EccStatus;
using sq::SecdedCode;

TEST(Secded, CheckBitsOfTheUsualWidths) {
  EXPECT_EQ(sq::secded_check_bits(64), 8);  // the (72, 64) code of block-RAM ECC
  EXPECT_EQ(sq::secded_check_bits(32), 7);
  EXPECT_EQ(sq::secded_check_bits(8), 5);
  EXPECT_EQ(sq::secded_check_bits(4), 4);  // Hamming (7, 4) + parity
  EXPECT_EQ(sq::secded_check_bits(1), 3);
  EXPECT_NE(error_of([] { SecdedCode c(65); }).find("1..64"), std::string::npos);
}

TEST(Secded, HammingSevenFourByHand) {
  // Data 1011b: data bits 0, 1, 3 sit at positions 3, 5, 7; 3 ^ 5 ^ 7 = 1, so only check
  // bit 0 (position 1) is set; 3 data ones + 1 check one is even: overall parity 0.
  const SecdedCode c(4);
  const sq::EccWord w = c.encode(0b1011);
  EXPECT_EQ(w.data, 0b1011u);
  EXPECT_EQ(w.check, 0b0001u);
  EccStatus st;
  EXPECT_EQ(c.decode(w, &st), 0b1011u);
  EXPECT_EQ(st, EccStatus::Clean);
}

TEST(Secded, EverySingleFlipIsCorrectedEveryDoubleFlipDetected) {
  for (int d : {1, 5, 8, 21, 64}) {
    const SecdedCode c(d);
    const uint64_t data = 0x9E3779B97F4A7C15ULL & (d == 64 ? ~0ULL : (1ULL << d) - 1);
    const sq::EccWord w = c.encode(data);
    for (int i = 0; i < c.codeword_bits(); ++i) {
      sq::EccWord x = w;
      c.flip(x, i);
      EccStatus st;
      EXPECT_EQ(c.decode(x, &st), data) << "d " << d << " bit " << i;
      EXPECT_EQ(st, EccStatus::Corrected) << "d " << d << " bit " << i;
      for (int j = i + 1; j < c.codeword_bits(); ++j) {
        sq::EccWord y = x;
        c.flip(y, j);
        c.decode(y, &st);
        EXPECT_EQ(st, EccStatus::Detected) << "d " << d << " bits " << i << ", " << j;
      }
    }
  }
}

TEST(Secded, SomeTripleFlipsAreMiscorrectedSilently) {
  // What SECDED cannot do: three errors look like one and are "corrected" wrongly.
  const SecdedCode c(64);
  const sq::EccWord w = c.encode(0);
  int wrong = 0;
  for (int i = 0; i < 20; ++i) {
    sq::EccWord x = w;
    c.flip(x, i);
    c.flip(x, i + 1);
    c.flip(x, i + 3);
    EccStatus st;
    const uint64_t read = c.decode(x, &st);
    EXPECT_EQ(st, EccStatus::Corrected);  // odd parity: taken for one error
    wrong += read != 0;
  }
  EXPECT_GT(wrong, 10);
}

}  // namespace
