// The bound checks that run before libtorch's readers, and checked JSON numbers.
#include <gtest/gtest.h>

#include <nlohmann/json.hpp>
#include <string>

#include "support/test_support.h"
#include "util/fs.h"
#include "util/json_number.h"
#include "util/pickle_bounds.h"
#include "util/zip_bounds.h"

namespace {

const std::string kSeed = std::string(SPACEQUANT_SOURCE_DIR) + "/fuzz/corpus/torch_zip/state_dict.pt";

}  // namespace

TEST(ZipBounds, AcceptsTorchSaveAndRefusesAClaimedSizeBeyondTheFile) {
  EXPECT_NO_THROW(sq::check_zip_bounds(kSeed));
  std::string z = sq::read_text_file(kSeed);
  const size_t dir = z.find(std::string("PK\x01\x02", 4));
  ASSERT_NE(dir, std::string::npos);
  z[dir + 24] = z[dir + 25] = z[dir + 26] = '\xff';  // uncompressed size of the first entry
  z[dir + 27] = '\x7f';
  const std::string path = ::testing::TempDir() + "/claims.pt";
  sq::write_file_atomic(path, z);
  const std::string e = sq::test::error_of([&] { sq::check_zip_bounds(path); });
  EXPECT_NE(e.find("claims.pt"), std::string::npos) << e;
  EXPECT_NE(e.find("refused"), std::string::npos) << e;
}

TEST(PickleBounds, RefusesALengthPastTheEndAndAnUnknownOpcode) {
  const uint8_t ok[] = {0x80, 2, 'X', 2, 0, 0, 0, 'h', 'i', '.'};
  EXPECT_NO_THROW(sq::check_pickle_bounds(ok, sizeof ok, "p"));
  const uint8_t huge[] = {0x80, 2, 'X', 0xff, 0xff, 0xff, 0x7f, '.'};
  EXPECT_NE(sq::test::error_of([&] { sq::check_pickle_bounds(huge, sizeof huge, "p"); }).find("claims 2147483647 bytes"),
            std::string::npos);
  const uint8_t unknown[] = {0x80, 2, 0xfe, '.'};
  EXPECT_NE(sq::test::error_of([&] { sq::check_pickle_bounds(unknown, sizeof unknown, "p"); }).find("unknown opcode"),
            std::string::npos);
  const uint8_t no_stop[] = {0x80, 2, 'N'};
  EXPECT_NE(sq::test::error_of([&] { sq::check_pickle_bounds(no_stop, sizeof no_stop, "p"); }).find("without STOP"),
            std::string::npos);
}

TEST(JsonNumber, IntegersOnlyInsideTheTypeAndFiniteDoubles) {
  using nlohmann::json;
  EXPECT_EQ(sq::json_number<int>(json(7), "k"), 7);
  EXPECT_EQ(sq::json_number<int>(json(-7), "k"), -7);
  EXPECT_EQ(sq::json_number<uint64_t>(json(uint64_t(1) << 63), "k"), uint64_t(1) << 63);
  for (const json& bad : {json(4.5), json(1e30), json(int64_t(1) << 40), json("7"), json(nullptr)})
    EXPECT_NE(sq::test::error_of([&] { sq::json_number<int>(bad, "'key'"); }).find("'key' must be an integer"),
              std::string::npos)
        << bad.dump();
  EXPECT_NE(sq::test::error_of([&] { sq::json_number<uint32_t>(json(-1), "k"); }).find("integer in [0,"), std::string::npos);
  EXPECT_DOUBLE_EQ(sq::json_number<double>(json(2), "k"), 2.0);
  EXPECT_NE(sq::test::error_of([&] { sq::json_number<double>(json("x"), "'d'"); }).find("finite number"), std::string::npos);
}
