// The zip bound check that runs before libtorch's zip reader, and checked JSON numbers.
// (The unpickler's own bounds: tests/models/test_torch_save.cpp.)
#include <gtest/gtest.h>

#include <nlohmann/json.hpp>
#include <string>

#include "support/test_support.h"
#include "util/fs.h"
#include "util/json_number.h"
#include "io/zip_bounds.h"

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
