// spacequant import end to end: PyTorch file -> checkpoint -> same outputs.
#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <torch/torch.h>

#include "helpers.h"
#include "models/state_dict.h"
#include "train/checkpoint.h"
#include "util/fs.h"

using ::testing::HasSubstr;
using ::testing::Not;

namespace {

std::string ref(const std::string& file) { return sq::test::torch_reference_dir() + "/" + file; }

double max_diff(const torch::Tensor& a, const torch::Tensor& b) { return (a - b).abs().max().item<double>(); }

}  // namespace

TEST(ImportCli, WholeMobileURSONetInfersBinsAndMatchesPyTorch) {
  SQ_REQUIRE_TORCH_REFERENCE();
  const std::string ckpt = sq::test::temp_dir("import_whole") + "/u.pt";
  auto r = sq::test::run_cli("import --torch " + ref("ursonet.pt") + " --out " + ckpt +
                             " --width-mult 0.75 --image-size 96x80");
  ASSERT_EQ(r.rc, 0) << r.output;
  EXPECT_THAT(r.output, Not(HasSubstr("backbone only")));

  auto loaded = sq::load_checkpoint(ckpt);
  EXPECT_EQ(loaded.meta.model.ori_bins, 4);
  EXPECT_EQ(loaded.meta.model.width_mult, 0.75);
  EXPECT_EQ(loaded.meta.model.image_h, 96);
  EXPECT_EQ(loaded.meta.model.image_w, 80);
  EXPECT_TRUE(loaded.meta.bits.is_null());
  EXPECT_EQ(loaded.meta.epoch, 0);

  const auto want = sq::read_torch_state_dict(ref("ursonet_ref.pt"));
  auto& m = loaded.model;
  m->eval();
  torch::NoGradGuard no_grad;
  auto [ori, pos] = m->forward(want.at("input"));
  EXPECT_LE(max_diff(ori, want.at("ori")), 1e-4);
  EXPECT_LE(max_diff(pos, want.at("pos")), 1e-4);

  // Existing output needs --force; --force overwrites.
  r = sq::test::run_cli("import --torch " + ref("ursonet.pt") + " --out " + ckpt + " --width-mult 0.75");
  EXPECT_NE(r.rc, 0);
  EXPECT_THAT(r.output, HasSubstr("--force"));
  r = sq::test::run_cli("import --torch " + ref("ursonet.pt") + " --out " + ckpt +
                        " --width-mult 0.75 --force --ori-bins 4");
  EXPECT_EQ(r.rc, 0) << r.output;
}

TEST(ImportCli, TorchvisionBackboneNeedsNoPartial) {
  SQ_REQUIRE_TORCH_REFERENCE();
  const std::string ckpt = sq::test::temp_dir("import_backbone") + "/b.pt";
  auto r = sq::test::run_cli("import --torch " + ref("backbone.pt") + " --out " + ckpt + " --ori-bins 8");
  ASSERT_EQ(r.rc, 0) << r.output;
  EXPECT_THAT(r.output, HasSubstr("classifier"));
  EXPECT_THAT(r.output, HasSubstr("backbone only"));
  auto loaded = sq::load_checkpoint(ckpt);
  EXPECT_EQ(loaded.meta.model.ori_bins, 8);
  const auto want = sq::read_torch_state_dict(ref("backbone_ref.pt"));
  loaded.model->eval();
  torch::NoGradGuard no_grad;
  EXPECT_LE(max_diff(loaded.model->backbone(want.at("input")), want.at("features")), 1e-4);
}

TEST(ImportCli, ErrorsNameTheKeyOrFile) {
  SQ_REQUIRE_TORCH_REFERENCE();
  const std::string dir = sq::test::temp_dir("import_errors");
  auto import = [&](const std::string& file, const std::string& extra) {
    return sq::test::run_cli("import --torch " + ref(file) + " --out " + dir + "/o.pt --force --width-mult 0.75 " + extra);
  };
  auto r = import("bad_unknown.pt", "");
  EXPECT_EQ(r.rc, 1);
  EXPECT_THAT(r.output, HasSubstr("'features.99.weight'"));
  r = import("bad_missing.pt", "");
  EXPECT_EQ(r.rc, 1);
  EXPECT_THAT(r.output, HasSubstr("'ori.1.bias'"));
  r = import("bad_shape.pt", "--partial");
  EXPECT_EQ(r.rc, 1);
  EXPECT_THAT(r.output, HasSubstr("'pos.0.weight'"));
  r = import("ursonet.pt", "--ori-bins 8");
  EXPECT_EQ(r.rc, 1);
  EXPECT_THAT(r.output, HasSubstr("--ori-bins 8 disagrees"));
  EXPECT_FALSE(sq::file_exists(dir + "/o.pt"));

  r = import("bad_missing.pt", "--partial");
  EXPECT_EQ(r.rc, 0) << r.output;
  EXPECT_THAT(r.output, HasSubstr("ori.1.bias"));
  r = import("bad_unknown.pt", "--partial");
  EXPECT_EQ(r.rc, 0) << r.output;
  EXPECT_THAT(r.output, HasSubstr("features.99.weight"));

  const std::string text = dir + "/notes.pt";
  sq::write_file_atomic(text, "not a zip");
  r = sq::test::run_cli("import --torch " + text + " --out " + dir + "/x.pt");
  EXPECT_EQ(r.rc, 1);
  EXPECT_THAT(r.output, HasSubstr(text));
  r = sq::test::run_cli("import --out " + dir + "/x.pt");
  EXPECT_NE(r.rc, 0);
  EXPECT_THAT(r.output, HasSubstr("--torch"));
}
