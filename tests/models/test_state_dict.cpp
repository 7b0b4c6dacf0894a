#include "models/state_dict.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <torch/torch.h>

#include "helpers.h"
#include "models/ursonet.h"
#include "models/weight_import.h"
#include "support/test_support.h"
#include "util/error.h"
#include "util/fs.h"

using ::testing::HasSubstr;

namespace {

std::string ref(const std::string& file) { return sq::test::torch_reference_dir() + "/" + file; }

// The Python reference Mobile-URSONet: width 0.75, 4 bins, input 96 x 80.
sq::ModelConfig ursonet_config() {
  sq::ModelConfig c;
  c.width_mult = 0.75;
  c.ori_bins = 4;
  c.image_h = 96;
  c.image_w = 80;
  return c;
}

void expect_close(const torch::Tensor& got, const torch::Tensor& want, const std::string& what) {
  ASSERT_EQ(got.sizes(), want.sizes()) << what;
  const double err = (got - want).abs().max().item<double>();
  const double scale = want.abs().max().item<double>();
  EXPECT_LE(err, 1e-4 * std::max(1.0, scale)) << what << ": max |diff| " << err << ", max |ref| " << scale;
  EXPECT_GT(scale, 1e-3) << what << ": reference output is degenerate";
}


// Checks that the model's eval outputs equal the Python ones on the reference input.
void expect_reference_outputs(sq::MobileURSONet& m) {
  const auto r = sq::read_torch_state_dict(ref("ursonet_ref.pt"));
  m->eval();
  torch::NoGradGuard no_grad;
  auto [ori, pos] = m->forward(r.at("input"));
  expect_close(m->backbone(r.at("input")), r.at("features"), "features");
  expect_close(ori, r.at("ori"), "ori logits");
  expect_close(pos, r.at("pos"), "pos");
}

}  // namespace

TEST(StateDict, ReadsDtypesViewsAndOffsets) {
  SQ_REQUIRE_TORCH_REFERENCE();
  for (const char* file : {"tensors.pt", "tensors_p4.pt"}) {
    SCOPED_TRACE(file);
    const auto sd = sq::read_torch_state_dict(ref(file));
    EXPECT_EQ(sd.size(), 10u);
    const auto base = torch::arange(12, torch::kFloat32).reshape({3, 4});
    EXPECT_TRUE(torch::equal(sd.at("base"), base));
    EXPECT_TRUE(torch::equal(sd.at("transposed"), base.t()));
    EXPECT_TRUE(torch::equal(sd.at("window"), base.slice(0, 1).slice(1, 1, 3)));
    EXPECT_EQ(sd.at("f64").dtype(), torch::kFloat64);
    EXPECT_TRUE(torch::equal(sd.at("f64"), torch::arange(6, torch::kFloat64).reshape({2, 3}) / 4));
    EXPECT_EQ(sd.at("i64").dtype(), torch::kInt64);
    EXPECT_EQ(sd.at("i64")[2].item<int64_t>(), 30000000000LL);
    EXPECT_EQ(sd.at("i64")[1].item<int64_t>(), -2);
    EXPECT_EQ(sd.at("i32").dtype(), torch::kInt32);
    EXPECT_EQ(sd.at("i32")[1].item<int>(), -8);
    EXPECT_EQ(sd.at("u8")[1].item<int>(), 255);
    EXPECT_EQ(sd.at("scalar").dim(), 0);
    EXPECT_EQ(sd.at("scalar").item<float>(), 3.5f);
    EXPECT_EQ(sd.at("empty").sizes().vec(), (std::vector<int64_t>{0, 3}));
    EXPECT_EQ(sd.at("flag").dtype(), torch::kBool);
    EXPECT_TRUE(sd.at("flag")[0].item<bool>());
  }
}

TEST(StateDict, ImportedMobileURSONetMatchesPyTorch) {
  SQ_REQUIRE_TORCH_REFERENCE();
  const auto sd = sq::read_torch_state_dict(ref("ursonet.pt"));
  EXPECT_EQ(sq::ori_bins_in_state_dict(sd, "ursonet.pt"), 4);
  sq::MobileURSONet m(ursonet_config());
  const auto r = sq::import_state_dict(m, sd, false, "ursonet.pt");
  EXPECT_TRUE(r.heads_from_file);
  EXPECT_TRUE(r.load.missing.empty());
  EXPECT_EQ(r.load.loaded.size(), sd.size());
  // 7 set by the script + 2 training-mode forwards
  EXPECT_EQ(m->named_buffers()["features.3.conv.1.1.num_batches_tracked"].item<int64_t>(), 9);
  expect_reference_outputs(m);
}

TEST(StateDict, ReadsAStateDictWrappedInATrainingCheckpoint) {
  SQ_REQUIRE_TORCH_REFERENCE();
  const auto sd = sq::read_torch_state_dict(ref("ursonet_ckpt.pt"));
  sq::MobileURSONet m(ursonet_config());
  sq::load_state_dict(*m, sd, false, "ursonet_ckpt.pt");
  expect_reference_outputs(m);
}

TEST(StateDict, TorchvisionBackboneLeavesHeadsAtInit) {
  SQ_REQUIRE_TORCH_REFERENCE();
  const auto sd = sq::read_torch_state_dict(ref("backbone.pt"));
  EXPECT_EQ(sq::ori_bins_in_state_dict(sd, "backbone.pt"), 0);
  torch::manual_seed(5);
  sq::MobileURSONet m(sq::ModelConfig{});
  const auto ori_before = m->ori->named_parameters()["1.weight"].clone();
  const auto r = sq::import_state_dict(m, sd, false, "backbone.pt");
  EXPECT_FALSE(r.heads_from_file);
  EXPECT_EQ(r.ignored, (std::vector<std::string>{"classifier.1.bias", "classifier.1.weight"}));
  EXPECT_TRUE(r.load.missing.empty());
  EXPECT_EQ(r.load.loaded.size(), sd.size() - 2);
  EXPECT_TRUE(torch::equal(m->ori->named_parameters()["1.weight"], ori_before));

  const auto want = sq::read_torch_state_dict(ref("backbone_ref.pt"));
  m->eval();
  torch::NoGradGuard no_grad;
  expect_close(m->backbone(want.at("input")), want.at("features"), "features");
}

TEST(StateDict, KeyErrorsNameTheKeyAndShapes) {
  SQ_REQUIRE_TORCH_REFERENCE();
  const auto good = sq::read_torch_state_dict(ref("ursonet.pt"));
  sq::MobileURSONet m(ursonet_config());

  auto msg = sq::test::error_of([&] { sq::load_state_dict(*m, sq::read_torch_state_dict(ref("bad_unknown.pt")), false, "bad_unknown.pt"); });
  EXPECT_THAT(msg, HasSubstr("'features.99.weight'"));
  EXPECT_THAT(msg, HasSubstr("unexpected"));
  EXPECT_THAT(msg, HasSubstr("bad_unknown.pt"));

  msg = sq::test::error_of([&] { sq::import_state_dict(m, sq::read_torch_state_dict(ref("bad_missing.pt")), false, "bad_missing.pt"); });
  EXPECT_THAT(msg, HasSubstr("missing key 'ori.1.bias'"));

  msg = sq::test::error_of([&] { sq::import_state_dict(m, sq::read_torch_state_dict(ref("bad_shape.pt")), true, "bad_shape.pt"); });
  EXPECT_THAT(msg, HasSubstr("'pos.0.weight'"));
  EXPECT_THAT(msg, HasSubstr("[4, 1280]"));
  EXPECT_THAT(msg, HasSubstr("[3, 1280]"));

  // A missing backbone key is an error even for a backbone-only file.
  auto sd = good;
  for (auto it = sd.begin(); it != sd.end();)
    it = it->first.rfind("features.", 0) == 0 ? std::next(it) : sd.erase(it);
  sd.erase("features.4.conv.1.1.running_var");
  msg = sq::test::error_of([&] { sq::import_state_dict(m, sd, false, "cut.pt"); });
  EXPECT_THAT(msg, HasSubstr("'features.4.conv.1.1.running_var'"));
  EXPECT_THAT(msg, HasSubstr("cut.pt"));

  // A backbone at another width says which option to fix.
  sq::MobileURSONet wide(sq::ModelConfig{});
  msg = sq::test::error_of([&] { sq::import_state_dict(wide, good, false, "ursonet.pt"); });
  EXPECT_THAT(msg, HasSubstr("features.0.0.weight"));
  EXPECT_THAT(msg, HasSubstr("--width-mult"));
}

TEST(StateDict, PartialReportsMissingAndUnexpected) {
  SQ_REQUIRE_TORCH_REFERENCE();
  auto sd = sq::read_torch_state_dict(ref("bad_unknown.pt"));
  sd.erase("ori.1.bias");
  sq::MobileURSONet m(ursonet_config());
  const auto r = sq::load_state_dict(*m, sd, true, "x.pt");
  EXPECT_EQ(r.missing, (std::vector<std::string>{"ori.1.bias"}));
  EXPECT_EQ(r.unexpected, (std::vector<std::string>{"features.99.weight"}));
  EXPECT_EQ(r.loaded.size(), sd.size() - 1);
}

TEST(StateDict, NotAZipFileNamesTheFile) {
  const std::string dir = sq::test::temp_dir("not_zip");
  const std::string path = dir + "/weights.pt";
  sq::write_file_atomic(path, "this is not a zip archive\n");
  auto msg = sq::test::error_of([&] { sq::read_torch_state_dict(path); });
  EXPECT_THAT(msg, HasSubstr(path));
  EXPECT_THAT(msg, HasSubstr("not a torch.save zip"));
  msg = sq::test::error_of([&] { sq::read_torch_state_dict(dir + "/absent.pt"); });
  EXPECT_THAT(msg, HasSubstr("cannot read PyTorch file"));
  EXPECT_THAT(msg, HasSubstr("absent.pt"));
}

TEST(StateDict, CheckpointOfAnotherKindIsRejected) {
  // A libtorch archive (torch::save of a module) has no data.pkl.
  const std::string path = sq::test::temp_dir("libtorch_archive") + "/m.pt";
  torch::nn::Linear lin(2, 2);
  torch::save(lin, path);
  const auto msg = sq::test::error_of([&] { sq::read_torch_state_dict(path); });
  EXPECT_THAT(msg, HasSubstr("m.pt"));
  EXPECT_THAT(msg, HasSubstr("not a state dict"));
}
