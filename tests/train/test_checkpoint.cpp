// Checkpoints: format 3 is a plain torch.save dict that round-trips the weights, SGD's
// momentum and the RNG; format 2 files (raw activation scales) load with their scales
// converted to the log domain, the same forward to the bit; format 1 files (libtorch
// archives, written before) still load, through the same bounded reader, optimizer state
// included.
#include <caffe2/serialize/inline_container.h>
#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <torch/torch.h>
#include <unistd.h>

#include <cstring>
#include <filesystem>
#include <nlohmann/json.hpp>

#include "io/torch_save.h"
#include "quant/act_quantizer.h"
#include "quant/quant_modules.h"
#include "quant/quantized_ursonet.h"
#include "support/test_support.h"
#include "support/tiny_dataset.h"
#include "train/checkpoint.h"
#include "util/checksum.h"
#include "util/strings.h"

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

TEST(Checkpoint, Format3RoundTripsWeightsMomentumAndRng) {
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
  EXPECT_EQ(loaded.meta.format, "spacequant.checkpoint/3");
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

// Format 2 held a learned activation scale raw ("X.scale", float32). Such a file, made
// here from a format 3 one as format 2 wrote it (names, float32 scales, both checksums),
// loads with every scale converted once (named in `converted` and by `info`), the same
// scales to the bit, the same exact-evaluation output, and the scales' momentum in the
// log domain (m_u = m_s / s).
TEST(Checkpoint, Format2RawActivationScalesConvertOnceToTheLogDomain) {
  const std::string dir = temp("sq_ckpt_v2_scales");
  torch::manual_seed(5);
  const sq::ModelConfig mc = sq::test::tiny_model_config();
  auto model = sq::make_ursonet(mc, sq::BitWidthConfig::load("paper", sq::LayerTable::build(mc)));
  for (auto& m : model->named_modules())
    if (auto* q = m.value()->as<sq::ActQuantizerImpl>(); q && q->options().learned)
      q->set_scale(0.01 + 0.2 * torch::rand({}).item<double>());
  auto sgd = stepped_sgd(model);
  std::map<std::string, double> scales;  // module -> scale, after the steps
  for (auto& m : model->named_modules())
    if (auto* q = m.value()->as<sq::ActQuantizerImpl>(); q && q->options().learned) scales[m.key()] = q->scale_value();
  ASSERT_GE(scales.size(), 10u);
  sq::CheckpointMeta meta;
  meta.model = mc;
  meta.epoch = 1;
  sq::save_checkpoint(dir + "/new.pt", model, meta, sgd.get());

  // Format 2's bytes: "X.scale" = float32(exp(u)), its momentum m_u * s in float32.
  sq::TorchDict root = sq::read_torch_dict(dir + "/new.pt");
  auto& weights = root.dicts.at("model").tensors;
  std::map<std::string, std::string> renamed;  // new key -> old key
  for (auto it = weights.begin(); it != weights.end();) {
    if (!sq::ends_with(it->first, ".log_scale")) {
      ++it;
      continue;
    }
    const std::string old = it->first.substr(0, it->first.size() - 9) + "scale";
    renamed[it->first] = old;
    weights[old] = torch::exp(it->second).to(torch::kFloat32);
    it = weights.erase(it);
  }
  ASSERT_EQ(renamed.size(), scales.size());
  sq::Fnv1a h;
  for (const auto& p : model->named_parameters(true)) {
    const std::string key = renamed.count(p.key()) ? renamed[p.key()] : p.key();
    const auto t = weights.at(key).contiguous();
    h.add(key);
    h.add(t.data_ptr(), t.numel() * t.element_size());
  }
  for (const auto& b : model->named_buffers(true)) {
    const auto t = b.value().contiguous();
    h.add(b.key());
    h.add(t.data_ptr(), t.numel() * t.element_size());
  }
  auto& momentum = root.dicts.at("optimizer").tensors;
  const auto params = model->parameters(true);
  for (auto& [key, m] : momentum) {
    const size_t group = std::stoul(key), index = std::stoul(key.substr(key.find('.') + 1));
    const torch::Tensor& p = params.at(2 * index + group);  // fresh_sgd's even / odd groups
    if (p.scalar_type() == torch::kFloat64) m = (m * torch::exp(p.detach())).to(torch::kFloat32);
  }
  sq::Fnv1a train;
  for (const auto& [key, m] : momentum) {
    train.add(key);
    const auto t = m.contiguous();
    train.add(t.data_ptr(), t.numel() * t.element_size());
  }
  const auto rng = root.tensors.at("torch_rng").contiguous();
  train.add(rng.data_ptr(), rng.numel() * rng.element_size());
  nlohmann::json j = nlohmann::json::parse(root.strings.at("meta"));
  j["format"] = "spacequant.checkpoint/2";
  j["weights_fnv1a"] = sq::hex64(h.value());
  j["train_fnv1a"] = train.hex();
  root.strings["meta"] = j.dump();
  sq::write_torch_dict(dir + "/old.pt", root);

  auto loaded = sq::load_checkpoint(dir + "/old.pt");  // the recorded checksums hold
  EXPECT_EQ(loaded.meta.format, "spacequant.checkpoint/2");
  EXPECT_EQ(loaded.converted.size(), scales.size());
  for (auto& m : loaded.model->named_modules())
    if (auto* q = m.value()->as<sq::ActQuantizerImpl>(); q && q->options().learned)
      EXPECT_EQ(q->scale_value(), scales.at(m.key())) << m.key();  // to the bit
  model->eval();
  loaded.model->eval();
  torch::NoGradGuard g;
  const auto x = torch::rand({2, 3, mc.image_h, mc.image_w});
  EXPECT_TRUE(torch::equal(model->backbone(x), loaded.model->backbone(x)));
  auto restored = fresh_sgd(loaded.model);
  sq::load_optimizer_state(dir + "/old.pt", *restored);
  const auto lp = loaded.model->parameters(true);
  for (size_t i = 0; i < params.size(); ++i)
    EXPECT_TRUE(torch::allclose(momentum_of(*sgd, params[i]), momentum_of(*restored, lp[i]), 1e-5, 1e-7)) << i;

  const auto info = sq::test::run_cli("info --checkpoint " + dir + "/old.pt");
  ASSERT_EQ(info.rc, 0) << info.output;
  const auto shown = nlohmann::json::parse(info.output.substr(info.output.find('{')));
  EXPECT_EQ(shown["converted_on_load"].size(), scales.size());
  EXPECT_TRUE(sq::load_checkpoint(dir + "/new.pt").converted.empty());
}
