// Bad input through the CLI: non-zero exit and a message naming the file, key or value.
#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <array>
#include <cstdio>
#include <filesystem>
#include <memory>
#include <string>
#include <unistd.h>

#include "support/test_support.h"
#include "util/fs.h"

namespace fs = std::filesystem;

namespace {

using sq::test::run_cli;

std::string tmp(const std::string& name) { return (fs::temp_directory_path() / name).string(); }

}  // namespace

TEST(CliErrors, UnknownCommandAndFlag) {
  auto r = run_cli("frobnicate");
  EXPECT_NE(r.rc, 0);
  EXPECT_THAT(r.output, ::testing::HasSubstr("unknown command 'frobnicate'"));
  r = run_cli("train --no-such-flag 1");
  EXPECT_NE(r.rc, 0);
  EXPECT_THAT(r.output, ::testing::HasSubstr("no-such-flag"));
}

TEST(CliErrors, UnreadableCheckpoint) {
  const std::string bad = tmp("sq_not_a_checkpoint.pt");
  sq::write_file_atomic(bad, "this is not a checkpoint");
  const std::string data = tmp("sq_cli_err_data");
  fs::create_directories(data + "/images/train");
  sq::write_file_atomic(data + "/train.json", "[]");
  auto r = run_cli("eval --data " + data + " --checkpoint " + bad);
  EXPECT_NE(r.rc, 0);
  EXPECT_THAT(r.output, ::testing::HasSubstr("sq_not_a_checkpoint.pt"));
  r = run_cli("eval --data " + data + " --checkpoint " + tmp("sq_missing.pt"));
  EXPECT_NE(r.rc, 0);
  EXPECT_THAT(r.output, ::testing::HasSubstr("sq_missing.pt"));
}

TEST(CliErrors, MalformedLabelsAndBadQuaternion) {
  const std::string data = tmp("sq_cli_bad_labels");
  fs::remove_all(data);
  fs::create_directories(data + "/images/train");
  sq::write_file_atomic(data + "/train.json", "[{\"filename\": \"a.jpg\", ");
  auto r = run_cli("train --data " + data + " --out " + tmp("sq_cli_bad_run") + " --force");
  EXPECT_NE(r.rc, 0);
  EXPECT_THAT(r.output, ::testing::HasSubstr("train.json"));
  sq::write_file_atomic(data + "/train.json",
                        "[{\"filename\": \"a.jpg\", \"q_vbs2tango\": [1, 0, 0], \"r_Vo2To_vbs_true\": [0, 0, 5]}]");
  r = run_cli("train --data " + data + " --out " + tmp("sq_cli_bad_run") + " --force");
  EXPECT_NE(r.rc, 0);
  EXPECT_THAT(r.output, ::testing::HasSubstr("q_vbs2tango"));
}

TEST(CliErrors, MissingImage) {
  const std::string data = tmp("sq_cli_missing_image");
  fs::remove_all(data);
  fs::create_directories(data + "/images/train");
  std::string labels = "[";
  for (int i = 0; i < 20; ++i)
    labels += std::string(i ? "," : "") + "{\"filename\": \"img" + std::to_string(i) +
              ".jpg\", \"q_vbs2tango\": [1, 0, 0, 0], \"r_Vo2To_vbs_true\": [0, 0, 5]}";
  sq::write_file_atomic(data + "/train.json", labels + "]");
  auto r = run_cli("train --data " + data + " --out " + tmp("sq_cli_missing_run") +
                   " --force --epochs 1 --image-size 32x32 --width-mult 0.25 --ori-bins 4");
  EXPECT_NE(r.rc, 0);
  EXPECT_THAT(r.output, ::testing::HasSubstr("img"));
  EXPECT_THAT(r.output, ::testing::HasSubstr(".jpg"));
}

TEST(CliErrors, MissingSplitFileIsNamed) {
  auto r = run_cli("train --data x --out " + tmp("sq_cli_split_run") + " --split /no/such/split.json --force");
  EXPECT_NE(r.rc, 0);
  EXPECT_THAT(r.output, ::testing::HasSubstr("--split '/no/such/split.json' does not exist"));
}

TEST(CliErrors, BadImageSizeNamesValue) {
  auto r = run_cli("train --data x --out " + tmp("sq_cli_size_run") + " --image-size 240by240 --force");
  EXPECT_NE(r.rc, 0);
  EXPECT_THAT(r.output, ::testing::HasSubstr("240by240"));
}

// Data-parallel flags and launch variables are checked even in one process.
TEST(CliErrors, BadDataParallelFlagsAndVariablesAreNamed) {
  const std::string out = tmp("sq_dp_flags_" + std::to_string(::getpid()));
  auto r = run_cli("train --data nowhere --out " + out + " --dist-backend mpi");
  EXPECT_NE(r.rc, 0);
  EXPECT_THAT(r.output, ::testing::HasSubstr("--dist-backend 'mpi': allowed: gloo, nccl"));
  r = run_cli("train --data nowhere --out " + out + " --dist-timeout 0");
  EXPECT_NE(r.rc, 0);
  EXPECT_THAT(r.output, ::testing::HasSubstr("--dist-timeout 0: must be at least 1 second"));
  r = sq::test::run_shell("RANK=2 WORLD_SIZE=2 " + std::string(SPACEQUANT_CLI_PATH) + " train --data nowhere --out " + out);
  EXPECT_NE(r.rc, 0);
  EXPECT_THAT(r.output, ::testing::HasSubstr("RANK='2' is not an integer in 0..1"));
  EXPECT_FALSE(fs::exists(out));
}
