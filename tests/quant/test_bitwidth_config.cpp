#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <unistd.h>

#include <array>
#include <filesystem>
#include <vector>

#include "quant/bitwidth_config.h"
#include "quant/fpga_spacepose_format.h"
#include "support/doc_examples.h"
#include "support/test_support.h"
#include "util/fs.h"

using ::testing::HasSubstr;
using sq::test::error_of;

namespace {

const sq::LayerTable& table() {
  static const sq::LayerTable t = sq::LayerTable::build(sq::ModelConfig{});
  return t;
}

nlohmann::json base() { return {{"format", "spacequant.bitwidths/1"}}; }

}  // namespace

TEST(BitWidthConfig, PaperPreset) {
  auto c = sq::BitWidthConfig::preset("paper", table());
  EXPECT_FALSE(c.is_float());
  EXPECT_EQ(c.input_bits(), 8);
  EXPECT_EQ(c.shared_act_bits(), 4);
  EXPECT_EQ(c.layer(0).weight_bits, 4);
  EXPECT_EQ(c.layer(1).weight_bits, 6);
  EXPECT_EQ(c.layer(2).weight_bits, 4);
  int threes = 0;
  for (int i = 0; i < 52; ++i) {
    EXPECT_EQ(c.layer(i).act_bits, 4) << i;
    threes += c.layer(i).weight_bits == 3;
  }
  EXPECT_EQ(threes, 49);
}

TEST(BitWidthConfig, UniformAndFloatPresets) {
  auto c = sq::BitWidthConfig::preset("w5a3", table());
  for (const auto& l : c.layers()) EXPECT_EQ(l.weight_bits * 10 + l.act_bits, 53);
  EXPECT_EQ(c.shared_act_bits(), 3);
  EXPECT_TRUE(sq::BitWidthConfig::preset("float", table()).is_float());
  EXPECT_TRUE(sq::BitWidthConfig::preset("float", table()).to_json().is_null());
  EXPECT_EQ(sq::BitWidthConfig::preset("int8", table()).layer(51).weight_bits, 8);
  EXPECT_THAT(error_of([] { sq::BitWidthConfig::preset("w9a4", table()); }), HasSubstr("weight_bits 9"));
  EXPECT_THAT(error_of([] { sq::BitWidthConfig::preset("w4a1", table()); }), HasSubstr("act_bits 1"));
  EXPECT_THAT(error_of([] { sq::BitWidthConfig::preset("int4x", table()); }), HasSubstr("paper"));
}

TEST(BitWidthConfig, JsonByNameAndIndexOverDefault) {
  auto j = base();
  j["default"] = {{"weight_bits", 6}, {"act_bits", 5}};
  j["layers"] = {{"features.0.0", {{"weight_bits", 4}, {"act_bits", 4}}}, {"7", {{"weight_bits", 1}}}};
  auto c = sq::BitWidthConfig::from_json(j, table(), "cfg.json");
  EXPECT_EQ(c.layer(0).weight_bits, 4);
  EXPECT_EQ(c.layer(0).act_bits, 4);
  EXPECT_EQ(c.layer(7).weight_bits, 1);
  EXPECT_EQ(c.layer(7).act_bits, 5);
  EXPECT_EQ(c.layer(8).weight_bits, 6);
  EXPECT_EQ(c.shared_act_bits(), 5);
  // Round trip through the full form.
  auto again = sq::BitWidthConfig::from_json(c.to_json(), table(), "round trip");
  for (int i = 0; i < 52; ++i) {
    EXPECT_EQ(again.layer(i).weight_bits, c.layer(i).weight_bits);
    EXPECT_EQ(again.layer(i).act_bits, c.layer(i).act_bits);
  }
}

TEST(BitWidthConfig, BadConfigsNameKeyValueAndAllowed) {
  auto bad = [](nlohmann::json j) { return error_of([&] { sq::BitWidthConfig::from_json(j, table(), "cfg.json"); }); };
  auto j = base();
  j["layers"] = {{"3", {{"weight_bits", 0}}}};
  EXPECT_THAT(bad(j), AllOf(HasSubstr("cfg.json"), HasSubstr("weight_bits 0"), HasSubstr("1..8")));
  j["layers"] = {{"3", {{"act_bits", 9}}}};
  EXPECT_THAT(bad(j), AllOf(HasSubstr("act_bits 9"), HasSubstr("2..8")));
  j["layers"] = {{"features.99.0", {{"weight_bits", 4}}}};
  EXPECT_THAT(bad(j), HasSubstr("features.99.0"));
  j["layers"] = {{"52", {{"weight_bits", 4}}}};
  EXPECT_THAT(bad(j), HasSubstr("52"));
  j = base();
  j["bitz"] = 3;
  EXPECT_THAT(bad(j), AllOf(HasSubstr("unknown key 'bitz'"), HasSubstr("shared_act_bits")));
  j = base();
  j["layers"] = {{"3", {{"wbits", 4}}}};
  EXPECT_THAT(bad(j), AllOf(HasSubstr("unknown key 'wbits'"), HasSubstr("weight_bits")));
  EXPECT_THAT(bad({{"format", "other/2"}}), HasSubstr("format"));
  j = base();
  j["layers"] = {{"0", {{"weight_bits", 4}}}, {"features.0.0", {{"weight_bits", 5}}}};
  EXPECT_THAT(bad(j), HasSubstr("twice"));
}

TEST(BitWidthConfig, ScaleModeKeysAreValidatedAndRoundTrip) {
  auto j = base();
  j["weight_scale"] = "learned";
  j["binary_scale"] = "const";
  auto c = sq::BitWidthConfig::from_json(j, table(), "cfg.json");
  EXPECT_EQ(c.weight_scale(), sq::WeightScaleMode::Learned);
  EXPECT_EQ(c.binary_scale(), sq::BinaryScaleMode::Const);
  auto again = sq::BitWidthConfig::from_json(c.to_json(), table(), "round trip");
  EXPECT_EQ(again.weight_scale(), sq::WeightScaleMode::Learned);
  EXPECT_EQ(again.binary_scale(), sq::BinaryScaleMode::Const);
  j["weight_scale"] = "minmax";
  EXPECT_THAT(error_of([&] { sq::BitWidthConfig::from_json(j, table(), "cfg.json"); }),
              AllOf(HasSubstr("cfg.json"), HasSubstr("\"minmax\""), HasSubstr("stats, learned")));
  j = base();
  j["binary_scale"] = 0.1;
  EXPECT_THAT(error_of([&] { sq::BitWidthConfig::from_json(j, table(), "cfg.json"); }),
              AllOf(HasSubstr("binary_scale 0.1"), HasSubstr("mean, const")));
}

TEST(BitWidthConfig, ADirectoryNamedLikeAPresetDoesNotShadowIt) {
  // A run directory called int8 in the working directory (train --out int8) is no config.
  const auto table = sq::LayerTable::build(sq::ModelConfig{});
  const auto here = std::filesystem::current_path();
  const auto tmp = std::filesystem::temp_directory_path() / ("sq_preset_dir_" + std::to_string(::getpid()));
  std::filesystem::create_directories(tmp / "int8");
  std::filesystem::current_path(tmp);
  const auto c = sq::BitWidthConfig::load("int8", table);
  std::filesystem::current_path(here);
  std::filesystem::remove_all(tmp);
  EXPECT_EQ(c.to_json(), sq::BitWidthConfig::preset("int8", table).to_json());
}

TEST(BitWidthConfig, NotJsonFileNamesIt) {
  const std::string path = testing::TempDir() + "sq_not_json.json";
  sq::write_file_atomic(path, "{weight_bits: 4");
  EXPECT_THAT(error_of([&] { sq::BitWidthConfig::load(path, table()); }),
              AllOf(HasSubstr("sq_not_json.json"), HasSubstr("malformed JSON")));
}

// The paper's mixed-precision map as the FPGA-SpacePose repository stores it
// (experiments/train/mobile_urso_mpq_240_240/model/bit_width.json there).
// The paper's own file, as docs/bitwidth-config.md shows it.
TEST(FpgaSpacePoseBits, ThePapersOwnFileIsThePaperPreset) {
  const auto c = sq::BitWidthConfig::load(sq::test::doc_example("bitwidth-config.md", "bits_fpga_spacepose.json"), table());
  EXPECT_EQ(c.to_json(), sq::BitWidthConfig::preset("paper", table()).to_json());
}

// The spacequant form's example of docs/bitwidth-config.md: layer by name and by index
// over the default.
TEST(BitWidthConfig, TheDocumentedExampleReads) {
  const auto c = sq::BitWidthConfig::load(sq::test::doc_example("bitwidth-config.md", "bits_mixed.json"), table());
  const std::vector<std::array<int, 3>> expected = {{0, 4, 4}, {7, 3, 8}, {1, 8, 8}, {51, 8, 8}};  // layer, w, a
  for (const auto& [layer, w, a] : expected) {
    EXPECT_EQ(c.layer(layer).weight_bits, w) << layer;
    EXPECT_EQ(c.layer(layer).act_bits, a) << layer;
  }
  EXPECT_EQ(c.input_bits(), 8);
  EXPECT_EQ(c.shared_act_bits(), 8);
}

TEST(FpgaSpacePoseBits, RoundTripsEveryLayerAndReadsTheInt8FormWithHeadKeys) {
  auto c = sq::BitWidthConfig::preset("paper", table());
  c.set_layer(3, {5, 6});   // features.2 expand
  c.set_layer(4, {2, 7});   // its depthwise
  c.set_layer(5, {7, 4});   // its projection (act = the shared quantizer's)
  c.set_layer(51, {8, 5});  // last conv
  const nlohmann::json f = sq::config_to_fpga_spacepose(c, table());
  EXPECT_EQ(f.at("inverted_residual").at(0), "[(None, None), (6, 4), (4,)]");
  EXPECT_EQ(f.at("inverted_residual").at(1), "[(5, 6), (2, 7), (7,)]");
  EXPECT_EQ(f.at("last_conv"), "(8, 5)");
  EXPECT_EQ(sq::BitWidthConfig::from_json(f, table(), "f").to_json(), c.to_json());

  // The repository's int8 file: block 1 lists an expand tuple it does not have, and the
  // heads' keys come along.
  nlohmann::json int8 = {{"image", "8"}, {"first_conv", "(8, 8)"}, {"last_conv", "(8, 8)"}, {"fully_connected", "(8, 8)"},
                         {"shared_act", "8"}, {"pooling", "8"},
                         {"inverted_residual", std::vector<std::string>(17, "[(8, 8), (8, 8), (8,)]")}};
  EXPECT_EQ(sq::BitWidthConfig::from_json(int8, table(), "i").to_json(),
            sq::BitWidthConfig::preset("int8", table()).to_json());
}

TEST(FpgaSpacePoseBits, BadValuesNameTheKey) {
  nlohmann::json j = sq::config_to_fpga_spacepose(sq::BitWidthConfig::preset("paper", table()), table());
  auto bad = [&](const std::string& key, const nlohmann::json& v) {
    nlohmann::json k = j;
    k[key] = v;
    return error_of([&] { sq::BitWidthConfig::from_json(k, table(), "bw.json"); });
  };
  EXPECT_THAT(bad("first_conv", "(4, x)"), HasSubstr("'x' is not a bit width"));
  EXPECT_THAT(bad("first_conv", "(4, 9)"), HasSubstr("act_bits 9 is not allowed"));
  EXPECT_THAT(bad("last_conv", "(4,)"), HasSubstr("last_conv: '(4,)' has 1 entries, expected 2"));
  EXPECT_THAT(bad("shared_act", "four"), HasSubstr("shared_act"));
  EXPECT_THAT(bad("inverted_residual", std::vector<std::string>(16, "[(3, 4), (3, 4), (3,)]")),
              HasSubstr("list of 17 block strings"));
  nlohmann::json b = j;
  b["inverted_residual"][4] = "[(3, 4), (None, 4), (3,)]";
  EXPECT_THAT(error_of([&] { sq::BitWidthConfig::from_json(b, table(), "bw.json"); }),
              HasSubstr("inverted_residual[4]: layer features.5.conv.1.0 (depthwise) needs bit widths, got None"));
  b = j;
  b["extra"] = 1;
  EXPECT_THAT(error_of([&] { sq::BitWidthConfig::from_json(b, table(), "bw.json"); }), HasSubstr("unknown key 'extra'"));
}
