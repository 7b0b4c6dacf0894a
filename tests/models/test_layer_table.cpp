#include "models/layer_table.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <algorithm>
#include <map>
#include <nlohmann/json.hpp>

#include "helpers.h"
#include "util/error.h"
#include "util/fs.h"

using ::testing::HasSubstr;

namespace {

sq::LayerTable table(double width = 1.0, int h = 240, int w = 240) {
  sq::ModelConfig c;
  c.width_mult = width;
  c.image_h = h;
  c.image_w = w;
  return sq::LayerTable::build(c);
}

std::pair<int, int> float_bits(const sq::LayerInfo&) { return {32, 32}; }

}  // namespace

TEST(LayerTable, FiftyTwoConvsWithTorchvisionTotals) {
  const auto t = table();
  ASSERT_EQ(t.layers().size(), 52u);
  EXPECT_EQ(t.total_params(), 2223872);  // torchvision mobilenet_v2().features
  EXPECT_EQ(t.feature_channels(), 1280);
  std::map<std::string, int> roles;
  int residual = 0;
  for (size_t i = 0; i < t.layers().size(); ++i) {
    const auto& l = t.layers()[i];
    EXPECT_EQ(l.index, static_cast<int>(i));
    ++roles[sq::layer_role_name(l.role)];
    residual += l.residual_out;
    EXPECT_EQ(l.params, int64_t(l.cout) * (l.cin / l.groups) * l.k * l.k) << l.name;
    EXPECT_EQ(l.bn_params, 2 * l.cout) << l.name;
    EXPECT_EQ(l.macs, int64_t(l.cout) * (l.cin / l.groups) * l.k * l.k * l.out_h * l.out_w) << l.name;
    if (i > 0) {
      EXPECT_EQ(l.cin, t.layers()[i - 1].cout) << l.name;
      EXPECT_EQ(l.in_h, t.layers()[i - 1].out_h) << l.name;
    }
  }
  EXPECT_EQ(roles["first"], 1);
  EXPECT_EQ(roles["expand"], 16);
  EXPECT_EQ(roles["depthwise"], 17);
  EXPECT_EQ(roles["project"], 17);
  EXPECT_EQ(roles["last"], 1);
  EXPECT_EQ(residual, 10);
}

TEST(LayerTable, NamesFollowTheStateDict) {
  const auto t = table();
  EXPECT_EQ(t.at(0).name, "features.0.0");
  EXPECT_EQ(t.at(0).bn_name, "features.0.1");
  EXPECT_EQ(t.at(1).name, "features.1.conv.0.0");
  EXPECT_EQ(t.at(2).name, "features.1.conv.1");
  EXPECT_EQ(t.at(2).bn_name, "features.1.conv.2");
  EXPECT_EQ(t.at(3).name, "features.2.conv.0.0");
  EXPECT_EQ(t.at(4).name, "features.2.conv.1.0");
  EXPECT_EQ(t.at(5).name, "features.2.conv.2");
  EXPECT_EQ(t.at(5).bn_name, "features.2.conv.3");
  EXPECT_EQ(t.at(51).name, "features.18.0");
  EXPECT_EQ(t.at(51).block, 18);
  // First row as SPEC section 3's example (params count the conv weights: 864).
  const auto& l0 = t.at(0);
  EXPECT_EQ(l0.out_h, 120);
  EXPECT_EQ(l0.out_w, 120);
  EXPECT_EQ(l0.macs, 12441600);
  EXPECT_EQ(l0.params, 864);
  // Block 3 (second 24-channel block) adds its input; block 2 changes the size.
  EXPECT_FALSE(t.find("features.2.conv.2").residual_out);
  EXPECT_TRUE(t.find("features.3.conv.2").residual_out);
}

TEST(LayerTable, OutputSizeUsesFloorWithPaddingKOver2) {
  const auto t = table(1.0, 97, 131);
  EXPECT_EQ(t.at(0).out_h, 49);
  EXPECT_EQ(t.at(0).out_w, 66);
  EXPECT_EQ(t.at(51).out_h, 4);
  EXPECT_EQ(t.at(51).out_w, 5);
  const auto tiny = table(1.0, 1, 1);
  EXPECT_EQ(tiny.at(51).out_h, 1);
}

TEST(LayerTable, WidthMultRoundsToEightAndKeepsLastAt1280OrMore) {
  EXPECT_EQ(table(0.5).at(0).cout, 16);
  EXPECT_EQ(table(0.5).feature_channels(), 1280);
  EXPECT_EQ(table(1.4).feature_channels(), 1792);
  EXPECT_EQ(table(0.35).at(2).cout, 8);  // 16 * 0.35 = 5.6 -> at least 8
  EXPECT_EQ(table(0.75).at(0).cout, 24);
}

TEST(LayerTable, FindByNameOrIndex) {
  const auto t = table();
  EXPECT_EQ(t.find("features.0.0").index, 0);
  EXPECT_EQ(t.find("7").index, 7);
  EXPECT_EQ(t.find("51").name, "features.18.0");
  EXPECT_EQ(t.find("features.17.conv.2").index, 50);
}

TEST(LayerTable, FindErrorsNameTheKeyAndTheAllowedForms) {
  const auto t = table();
  for (const std::string key : {"features.0.1", "52", "-1", "conv7", ""}) {
    try {
      t.find(key);
      ADD_FAILURE() << "no error for '" << key << "'";
    } catch (const sq::Error& e) {
      EXPECT_THAT(e.what(), HasSubstr("'" + key + "'"));
      EXPECT_THAT(e.what(), HasSubstr("features.0.0"));
      EXPECT_THAT(e.what(), HasSubstr("features.18.0"));
      EXPECT_THAT(e.what(), HasSubstr("0..51"));
    }
  }
  EXPECT_THROW(t.at(52), sq::Error);
}

TEST(LayerTable, InvalidConfigIsAnError) {
  sq::ModelConfig c;
  c.width_mult = 0;
  try {
    sq::LayerTable::build(c);
    FAIL() << "no error";
  } catch (const sq::Error& e) {
    EXPECT_THAT(e.what(), HasSubstr("width_mult"));
  }
}

TEST(LayerTable, JsonHasSpecFieldsAndTotals) {
  const auto t = table();
  const auto j = t.to_json(float_bits);
  ASSERT_EQ(j["layers"].size(), 52u);
  EXPECT_EQ(j["total_params"], 2223872);
  EXPECT_EQ(j["total_macs"], t.total_macs());
  const auto& r = j["layers"][0];
  for (const char* k : {"index", "name", "role", "cin", "cout", "k", "stride", "groups", "out_h",
                        "out_w", "params", "macs", "weight_bits", "act_bits"})
    EXPECT_TRUE(r.contains(k)) << k;
  EXPECT_EQ(r.size(), 14u);
  EXPECT_EQ(r["role"], "first");
  EXPECT_EQ(r["weight_bits"], 32);
  const auto j8 = t.to_json([](const sq::LayerInfo& l) { return std::make_pair(l.index % 8 + 1, 8); });
  EXPECT_EQ(j8["layers"][3]["weight_bits"], 4);
  EXPECT_EQ(j8["layers"][3]["act_bits"], 8);
}

TEST(LayerTable, TextTableHasEveryLayer) {
  const std::string text = table().to_text(float_bits);
  EXPECT_THAT(text, HasSubstr("features.0.0"));
  EXPECT_THAT(text, HasSubstr("features.18.0"));
  EXPECT_THAT(text, HasSubstr("2223872"));
  EXPECT_THAT(text, HasSubstr("120x120"));
  EXPECT_THAT(text, HasSubstr("f32"));
  EXPECT_EQ(std::count(text.begin(), text.end(), '\n'), 1 + 52 + 2);
}

// ---- against torchvision (forward hooks on the 52 convs) ----

TEST(LayerTableTorchvision, InfoJsonMatchesEveryRow) {
  SQ_REQUIRE_TORCH_REFERENCE();
  const auto ref = sq::read_json_file(sq::test::torch_reference_dir() + "/layers.json");
  ASSERT_GE(ref.size(), 4u);
  for (const auto& cfg : ref) {
    const double width = cfg["width_mult"];
    const int h = cfg["h"], w = cfg["w"];
    const std::string what = "width " + std::to_string(width) + " at " + std::to_string(h) + "x" +
                             std::to_string(w);
    const auto run = sq::test::run_cli("info --json --image-size " + std::to_string(h) + "x" +
                                       std::to_string(w) + " --width-mult " + std::to_string(width));
    ASSERT_EQ(run.rc, 0) << run.output;
    const auto got = nlohmann::json::parse(run.output);
    const auto& rows = cfg["layers"];
    ASSERT_EQ(rows.size(), 52u) << what;
    ASSERT_EQ(got["layers"].size(), rows.size()) << what;
    int64_t total_params = 0, total_macs = 0;
    const auto lib = table(width, h, w);
    for (size_t i = 0; i < rows.size(); ++i) {
      const auto& e = rows[i];
      const auto& g = got["layers"][i];
      const std::string where = what + ", row " + std::to_string(i) + " " + e["name"].get<std::string>();
      EXPECT_EQ(g["index"], i) << where;
      for (const char* k : {"name", "role", "cin", "cout", "k", "stride", "groups", "out_h", "out_w",
                            "params", "macs"})
        EXPECT_EQ(g[k], e[k]) << where << ": " << k;
      EXPECT_EQ(g["weight_bits"], 32) << where;
      EXPECT_EQ(g["act_bits"], 32) << where;
      EXPECT_EQ(lib.at(i).bn_name, e["bn_name"]) << where;
      EXPECT_EQ(lib.at(i).k / 2, e["padding"]) << where;
      EXPECT_EQ(lib.at(i).residual_out, e["residual"]) << where;
      total_params += e["params"].get<int64_t>() + e["bn_params"].get<int64_t>();
      total_macs += e["macs"].get<int64_t>();
    }
    EXPECT_EQ(got["total_params"], total_params) << what;
    EXPECT_EQ(got["total_params"], cfg["features_params"]) << what;
    EXPECT_EQ(got["total_macs"], total_macs) << what;
  }
}

// ---- the info command ----

TEST(InfoCli, TextTableAndOptionErrors) {
  auto r = sq::test::run_cli("info");
  EXPECT_EQ(r.rc, 0) << r.output;
  EXPECT_THAT(r.output, HasSubstr("features.18.0"));
  EXPECT_THAT(r.output, HasSubstr("2223872"));
  // The allocator the build links is the one the binary runs on.
  EXPECT_THAT(r.output, HasSubstr(std::string("allocator: ") + SPACEQUANT_ALLOCATOR_NAME));
  r = sq::test::run_cli("--version");
  EXPECT_EQ(r.rc, 0) << r.output;
  EXPECT_THAT(r.output, HasSubstr(std::string("allocator ") + SPACEQUANT_ALLOCATOR_NAME));

  r = sq::test::run_cli("info --bits float --json");
  EXPECT_EQ(r.rc, 0) << r.output;
  EXPECT_EQ(nlohmann::json::parse(r.output)["total_params"], 2223872);

  r = sq::test::run_cli("info --bits paper --json");
  EXPECT_EQ(r.rc, 0) << r.output;
  const auto paper = nlohmann::json::parse(r.output)["layers"];
  EXPECT_EQ(paper[0]["weight_bits"], 4);
  EXPECT_EQ(paper[1]["weight_bits"], 6);
  EXPECT_EQ(paper[2]["weight_bits"], 4);
  EXPECT_EQ(paper[3]["weight_bits"], 3);
  EXPECT_EQ(paper[51]["act_bits"], 4);

  r = sq::test::run_cli("info --bits w4a9");
  EXPECT_NE(r.rc, 0);
  EXPECT_THAT(r.output, HasSubstr("act_bits 9"));

  r = sq::test::run_cli("info --image-size 240");
  EXPECT_NE(r.rc, 0);
  EXPECT_THAT(r.output, HasSubstr("'240'"));

  r = sq::test::run_cli("info --width-mult 0");
  EXPECT_NE(r.rc, 0);
  EXPECT_THAT(r.output, HasSubstr("width_mult"));

  r = sq::test::run_cli("info --help");
  EXPECT_EQ(r.rc, 0);
  EXPECT_THAT(r.output, HasSubstr("--image-size"));
}
