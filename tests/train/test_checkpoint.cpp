// Checkpoints: format 2 is a plain torch.save dict that round-trips the weights, SGD's
// momentum and the RNG; format 1 files (libtorch archives, written before) still load,
// through the same bounded reader, optimizer state included.
#include <caffe2/serialize/inline_container.h>
#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <torch/torch.h>
#include <unistd.h>

#include <cstring>
#include <filesystem>
#include <nlohmann/json.hpp>

#include "quant/quantized_ursonet.h"
#include "support/test_support.h"
#include "support/tiny_dataset.h"
#include "train/checkpoint.h"
#include "util/checksum.h"

namespace fs = std::filesystem;

namespace {

std::string temp(const std::string& name) {
  const std::string dir = (fs::temp_directory_path() / (name + "_" + std::to_string(::getpid()))).string();
  fs::remove_all(dir);
  fs::create_directories(dir);
  return dir;
}

// Two parameter groups, like the trainer's.
std::unique_ptr<torch::optim::SGD> fresh_sgd(sq::MobileURSONet& model) {
  std::vector<torch::Tensor> even, odd;
  const auto params = model->parameters(true);
  for (size_t i = 0; i < params.size(); ++i) (i % 2 ? odd : even).push_back(params[i]);
  std::vector<torch::optim::OptimizerParamGroup> groups;
  groups.emplace_back(even);
  groups.emplace_back(odd);
  return std::make_unique<torch::optim::SGD>(std::move(groups), torch::optim::SGDOptions(0.01).momentum(0.9));
}

// Two momentum steps: buffers that differ from the gradients and from each other.
std::unique_ptr<torch::optim::SGD> stepped_sgd(sq::MobileURSONet& model) {
  auto sgd = fresh_sgd(model);
  for (int step = 0; step < 2; ++step) {
    for (auto& p : model->parameters(true)) p.mutable_grad() = torch::randn_like(p);
    sgd->step();
  }
  return sgd;
}

torch::Tensor momentum_of(torch::optim::SGD& sgd, const torch::Tensor& p) {
  auto& s = static_cast<torch::optim::SGDParamState&>(*sgd.state().at(c10::guts::to_string(p.unsafeGetTensorImpl())));
  return s.momentum_buffer();
}

void expect_same_momentum(torch::optim::SGD& a, sq::MobileURSONet& ma, torch::optim::SGD& b, sq::MobileURSONet& mb) {
  const auto pa = ma->parameters(true), pb = mb->parameters(true);
  ASSERT_EQ(pa.size(), pb.size());
  ASSERT_EQ(b.state().size(), pa.size());
  for (size_t i = 0; i < pa.size(); ++i) EXPECT_TRUE(torch::equal(momentum_of(a, pa[i]), momentum_of(b, pb[i]))) << i;
}

// What spacequant wrote before format 2: a libtorch OutputArchive with the model as a
// sub-archive, the optimizer's own archive as bytes, the RNG and the meta as a string.
void write_format_1(const std::string& path, sq::MobileURSONet& model, torch::optim::SGD& sgd) {
  torch::serialize::OutputArchive archive, model_archive, opt_archive;
  model->save(model_archive);
  archive.write("model", model_archive);
  sgd.save(opt_archive);
  std::string bytes;
  opt_archive.save_to([&bytes](const void* data, size_t n) {
    bytes.append(static_cast<const char*>(data), n);
    return n;
  });
  auto opt = torch::empty({static_cast<int64_t>(bytes.size())}, torch::kUInt8);
  std::memcpy(opt.data_ptr(), bytes.data(), bytes.size());
  archive.write("optimizer_bytes", opt);
  const torch::Tensor rng = at::detail::getDefaultCPUGenerator().get_state();
  archive.write("torch_rng", rng);
  sq::Fnv1a train;
  train.add(opt.data_ptr(), opt.numel());
  train.add(rng.data_ptr(), rng.numel());
  const nlohmann::json meta = {{"format", "spacequant.checkpoint/1"},
                               {"model", sq::model_config_to_json(model->config())},
                               {"bits", sq::model_bits(*model).to_json()},
                               {"epoch", 3},
                               {"train_state", {{"history", nlohmann::json::array()}}},
                               {"weights_fnv1a", sq::hex64(sq::state_fingerprint(model, sq::StateSet::Everything))},
                               {"train_fnv1a", train.hex()}};
  archive.write("meta", c10::IValue(meta.dump()));
  archive.save_to(path);
}

}  // namespace

TEST(Checkpoint, Format2RoundTripsWeightsMomentumAndRng) {
  const std::string dir = temp("sq_ckpt_v2");
  torch::manual_seed(3);
  sq::MobileURSONet model(sq::test::tiny_model_config());
  auto sgd = stepped_sgd(model);
  sq::CheckpointMeta meta;
  meta.model = model->config();
  meta.epoch = 2;
  const torch::Tensor rng = at::detail::getDefaultCPUGenerator().get_state();
  sq::save_checkpoint(dir + "/last.pt", model, meta, sgd.get());

  // A plain torch.save archive: no TorchScript code inside.
  caffe2::serialize::PyTorchStreamReader reader(dir + "/last.pt");
  for (const std::string& r : reader.getAllRecords()) EXPECT_EQ(r.find("code/"), std::string::npos) << r;
  EXPECT_TRUE(reader.hasRecord("data.pkl"));

  auto loaded = sq::load_checkpoint(dir + "/last.pt");
  EXPECT_EQ(loaded.meta.format, "spacequant.checkpoint/2");
  EXPECT_EQ(loaded.meta.epoch, 2);
  EXPECT_EQ(sq::state_fingerprint(loaded.model, sq::StateSet::Everything),
            sq::state_fingerprint(model, sq::StateSet::Everything));
  torch::rand({100});  // move the generator on; the load must bring it back
  auto restored = fresh_sgd(loaded.model);
  sq::load_optimizer_state(dir + "/last.pt", *restored);
  expect_same_momentum(*sgd, model, *restored, loaded.model);
  EXPECT_TRUE(torch::equal(at::detail::getDefaultCPUGenerator().get_state(), rng));

  // Without an optimizer there is nothing to resume from.
  sq::save_checkpoint(dir + "/weights.pt", model, meta);
  auto other = fresh_sgd(model);
  EXPECT_THAT(sq::test::error_of([&] { sq::load_optimizer_state(dir + "/weights.pt", *other); }),
              ::testing::HasSubstr("has no optimizer state"));
}

TEST(Checkpoint, Format1FilesStillLoadWithTheirOptimizerState) {
  const std::string dir = temp("sq_ckpt_v1");
  torch::manual_seed(4);
  sq::MobileURSONet model(sq::test::tiny_model_config());
  auto sgd = stepped_sgd(model);
  write_format_1(dir + "/old.pt", model, *sgd);
  // A TorchScript archive: its code records are there, and never compiled on reading.
  caffe2::serialize::PyTorchStreamReader reader(dir + "/old.pt");
  bool has_code = false;
  for (const std::string& r : reader.getAllRecords()) has_code = has_code || r.find("code/") != std::string::npos;
  EXPECT_TRUE(has_code);

  auto loaded = sq::load_checkpoint(dir + "/old.pt");
  EXPECT_EQ(loaded.meta.format, "spacequant.checkpoint/1");
  EXPECT_EQ(loaded.meta.epoch, 3);
  EXPECT_EQ(sq::state_fingerprint(loaded.model, sq::StateSet::Everything),
            sq::state_fingerprint(model, sq::StateSet::Everything));
  auto restored = fresh_sgd(loaded.model);
  sq::load_optimizer_state(dir + "/old.pt", *restored);
  expect_same_momentum(*sgd, model, *restored, loaded.model);
}
