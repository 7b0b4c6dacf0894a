// The kill -9 campaign in small: Float32 training killed three times with SIGKILL (the
// third the moment a checkpoint is being written), resumed, and its end state (last.pt's
// weight checksum, metrics.csv less seconds) equal to an uninterrupted run's.
// scripts/kill_campaign.sh runs the full campaign (docs/measurements.md, "Kill -9 campaigns").
#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <unistd.h>

#include <filesystem>

#include "support/test_support.h"
#include "util/fs.h"

namespace fs = std::filesystem;

TEST(KillCampaign, KilledTrainingResumesToTheUninterruptedEndState) {
  const std::string out = (fs::temp_directory_path() / ("sq_kill_campaign_" + std::to_string(::getpid()))).string();
  fs::remove_all(out);
  const auto r = sq::test::run_shell(std::string(SPACEQUANT_SOURCE_DIR) + "/scripts/kill_campaign.sh --kills 3 " +
                                     "--commands train --seed 7 --out " + out + " --bin " + SPACEQUANT_CLI_PATH);
  ASSERT_EQ(r.rc, 0) << r.output;
  // Three kills, all resumed to the uninterrupted end state. The third waits for a
  // checkpoint write to kill inside it (a few milliseconds: on a loaded machine it can be
  // missed, so that count is not asserted).
  EXPECT_THAT(r.output, ::testing::ContainsRegex("\\| train \\| 3 \\| [01] \\| 3 \\| 0 \\| [0-9]+ \\|"));
  // Not vacuous: the reference's state holds a checksum, and the runs trained.
  const std::string state = sq::read_text_file(out + "/train_reference.state");
  EXPECT_THAT(state, ::testing::ContainsRegex("\"weights_fnv1a\": \"[0-9a-f]{16}\""));
  EXPECT_THAT(state, ::testing::HasSubstr("\n6,"));  // six epochs in metrics.csv
}
