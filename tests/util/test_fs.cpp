#include <gtest/gtest.h>
#include <gmock/gmock.h>

#include <filesystem>
#include <nlohmann/json.hpp>

#include "util/error.h"
#include "util/fs.h"

namespace fs = std::filesystem;

TEST(Fs, AtomicWriteLeavesNoTemporary) {
  auto dir = fs::temp_directory_path() / "sq_test_fs";
  fs::remove_all(dir);
  fs::create_directories(dir);
  auto path = (dir / "a.json").string();
  sq::write_json_atomic(path, {{"x", 1}});
  EXPECT_EQ(sq::read_json_file(path)["x"], 1);
  int files = 0;
  for (auto& e : fs::directory_iterator(dir)) { (void)e; ++files; }
  EXPECT_EQ(files, 1);
}

TEST(Fs, MalformedJsonNamesFile) {
  auto path = (fs::temp_directory_path() / "sq_bad.json").string();
  sq::write_file_atomic(path, "{\"a\": ");
  try {
    sq::read_json_file(path);
    FAIL() << "no error";
  } catch (const sq::Error& e) {
    EXPECT_THAT(e.what(), ::testing::HasSubstr("sq_bad.json"));
    EXPECT_THAT(e.what(), ::testing::HasSubstr("malformed JSON"));
  }
}

TEST(Fs, RefusesNonEmptyDirWithoutForce) {
  auto dir = fs::temp_directory_path() / "sq_test_nonempty";
  fs::remove_all(dir);
  fs::create_directories(dir);
  sq::write_file_atomic((dir / "f").string(), "x");
  EXPECT_THROW(sq::prepare_output_dir(dir.string(), false, "run directory"), sq::Error);
  EXPECT_NO_THROW(sq::prepare_output_dir(dir.string(), true, "run directory"));
}
