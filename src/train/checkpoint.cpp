#include "train/checkpoint.h"

#include <caffe2/serialize/inline_container.h>
#include <torch/torch.h>
#include <unistd.h>

#include <cstdio>
#include <cstring>
#include <filesystem>

#include "quant/quant_backbone.h"
#include "util/checksum.h"
#include "util/error.h"
#include "util/fs.h"
#include "util/pickle_bounds.h"
#include "util/zip_bounds.h"

namespace sq {

namespace {

constexpr const char* kFormat = "spacequant.checkpoint/1";

nlohmann::json meta_to_json(const CheckpointMeta& m, uint64_t weights, const std::string& train) {
  return {{"format", kFormat},
          {"model", model_config_to_json(m.model)},
          {"bits", m.bits},
          {"epoch", m.epoch},
          {"train_state", m.train_state},
          {"weights_fnv1a", hex64(weights)},
          {"train_fnv1a", train}};
}

// The training state's records ("optimizer_bytes": the optimizer's own archive as
// bytes, "torch_rng"): what "train_fnv1a" covers, so a corrupted momentum buffer is
// found like a corrupted weight.
std::string train_checksum(const torch::Tensor& optimizer_bytes, const torch::Tensor& rng) {
  Fnv1a h;
  for (const torch::Tensor& t : {optimizer_bytes, rng})
    if (t.defined()) h.add(t.data_ptr(), t.numel() * t.element_size());
  return h.hex();
}

torch::Tensor bytes_tensor(const std::string& bytes) {
  auto t = torch::empty({static_cast<int64_t>(bytes.size())}, torch::kUInt8);
  if (!bytes.empty()) std::memcpy(t.data_ptr(), bytes.data(), bytes.size());
  return t;
}

// Every pickle of the archive, checked before libtorch's unpickler trusts its lengths.
void check_archive_pickles(const std::string& path) {
  try {
    caffe2::serialize::PyTorchStreamReader reader(path);
    for (const std::string& name : reader.getAllRecords()) {
      if (name.size() < 4 || name.compare(name.size() - 4, 4, ".pkl") != 0) continue;
      at::DataPtr data;
      size_t size = 0;
      std::tie(data, size) = reader.getRecord(name);
      check_pickle_bounds(static_cast<const uint8_t*>(data.get()), size, "checkpoint '" + path + "' record '" + name + "'");
    }
  } catch (const c10::Error& e) {
    SQ_FAIL("checkpoint '" << path << "' is not a readable spacequant checkpoint (" << e.what_without_backtrace() << ")");
  }
}

torch::serialize::InputArchive open_archive(const std::string& path) {
  SQ_CHECK(file_exists(path), "checkpoint '" << path << "' does not exist");
  check_zip_bounds(path);
  check_archive_pickles(path);
  torch::serialize::InputArchive archive;
  try {
    archive.load_from(path);
  } catch (const c10::Error& e) {
    SQ_FAIL("checkpoint '" << path << "' is not a readable spacequant checkpoint (" << e.what_without_backtrace()
                           << ")");
  }
  return archive;
}

torch::Tensor optional_tensor(torch::serialize::InputArchive& archive, const std::string& key) {
  torch::Tensor t;
  if (!archive.try_read(key, t)) return {};
  return t;
}

CheckpointMeta meta_from_archive(torch::serialize::InputArchive& archive, const std::string& path) {
  c10::IValue v;
  SQ_CHECK(archive.try_read("meta", v) && v.isString(),
           "checkpoint '" << path << "' has no 'meta' record: not a spacequant checkpoint"
                          << " (PyTorch state dicts are converted with `spacequant import`)");
  nlohmann::json j;
  try {
    j = nlohmann::json::parse(v.toStringRef());
  } catch (const nlohmann::json::exception& e) {
    SQ_FAIL("checkpoint '" << path << "': malformed meta record: " << e.what());
  }
  SQ_CHECK(j.value("format", "") == kFormat,
           "checkpoint '" << path << "': format '" << j.value("format", "") << "', expected '" << kFormat << "'");
  CheckpointMeta m;
  m.model = model_config_from_json(j.at("model"), path + ": model");
  m.bits = j.value("bits", nlohmann::json());
  m.epoch = j.value("epoch", 0);
  m.train_state = j.value("train_state", nlohmann::json());
  m.weights_checksum = j.value("weights_fnv1a", "");
  m.train_checksum = j.value("train_fnv1a", "");
  return m;
}

// Reading a damaged archive can fail anywhere in libtorch's unpickler (TorchScript errors
// are not c10::Error): every failure becomes an error naming the file.
template <class F>
auto reading(const std::string& path, F&& f) -> decltype(f()) {
  try {
    return f();
  } catch (const Error&) {
    throw;
  } catch (const c10::Error& e) {
    SQ_FAIL("checkpoint '" << path << "' is not a readable spacequant checkpoint (" << e.what_without_backtrace()
                           << ")");
  } catch (const std::exception& e) {
    SQ_FAIL("checkpoint '" << path << "' is not a readable spacequant checkpoint (" << e.what() << ")");
  }
}

}  // namespace

void save_checkpoint(const std::string& path, MobileURSONet& model, const CheckpointMeta& meta,
                     torch::optim::Optimizer* optimizer) {
  torch::serialize::OutputArchive archive;
  torch::serialize::OutputArchive model_archive;
  model->save(model_archive);
  archive.write("model", model_archive);
  CheckpointMeta m = meta;
  m.bits = model->bits().to_json();  // the model's own bit widths, whatever the caller passed
  torch::Tensor optimizer_bytes;
  if (optimizer) {
    torch::serialize::OutputArchive opt_archive;
    optimizer->save(opt_archive);
    std::string bytes;
    opt_archive.save_to([&bytes](const void* data, size_t n) {
      bytes.append(static_cast<const char*>(data), n);
      return n;
    });
    optimizer_bytes = bytes_tensor(bytes);
    archive.write("optimizer_bytes", optimizer_bytes);
  }
  // The generator state makes dropout (and anything else drawing from torch's RNG)
  // continue exactly on --resume.
  const torch::Tensor rng = at::detail::getDefaultCPUGenerator().get_state();
  archive.write("torch_rng", rng);
  archive.write("meta", c10::IValue(meta_to_json(m, state_fingerprint(model, StateSet::Everything),
                                                 train_checksum(optimizer_bytes, rng))
                                        .dump()));
  const std::string tmp = path + ".tmp." + std::to_string(::getpid());
  try {
    archive.save_to(tmp);
  } catch (const c10::Error& e) {
    std::remove(tmp.c_str());
    SQ_FAIL("cannot write checkpoint '" << path << "': " << e.what_without_backtrace());
  }
  std::error_code ec;
  std::filesystem::rename(tmp, path, ec);
  SQ_CHECK(!ec, "cannot rename '" << tmp << "' to '" << path << "': " << ec.message());
}

CheckpointMeta read_checkpoint_meta(const std::string& path) {
  return reading(path, [&] {
    auto archive = open_archive(path);
    return meta_from_archive(archive, path);
  });
}

LoadedCheckpoint load_checkpoint(const std::string& path) {
  return reading(path, [&] {
    auto archive = open_archive(path);
    LoadedCheckpoint out;
    out.meta = meta_from_archive(archive, path);
    // The bit widths recorded with the weights rebuild the same (quantized) model.
    out.model = MobileURSONet(
        out.meta.model, BitWidthConfig::from_json(out.meta.bits, LayerTable::build(out.meta.model), path + ": bits"));
    torch::serialize::InputArchive model_archive;
    SQ_CHECK(archive.try_read("model", model_archive), "checkpoint '" << path << "' has no model weights");
    try {
      out.model->load(model_archive);
    } catch (const c10::Error& e) {
      SQ_FAIL("checkpoint '" << path << "': weights do not match its model config ("
                             << e.what_without_backtrace() << ")");
    }
    // Checkpoints written before the checksum have none; every later one must match it.
    if (!out.meta.weights_checksum.empty()) {
      const std::string actual = hex64(state_fingerprint(out.model, StateSet::Everything));
      SQ_CHECK(actual == out.meta.weights_checksum,
               "checkpoint '" << path << "': its weights do not match the checksum recorded when it was written ("
                              << actual << ", recorded " << out.meta.weights_checksum
                              << "): the file changed after writing; use another checkpoint or retrain");
    }
    if (!out.meta.train_checksum.empty()) {
      const std::string actual = train_checksum(optional_tensor(archive, "optimizer_bytes"), optional_tensor(archive, "torch_rng"));
      SQ_CHECK(actual == out.meta.train_checksum,
               "checkpoint '" << path << "': its training state (optimizer, RNG) does not match the checksum recorded "
                              << "when it was written (" << actual << ", recorded " << out.meta.train_checksum
                              << "): the file changed after writing; use another checkpoint or retrain");
    }
    return out;
  });
}

void load_optimizer_state(const std::string& path, torch::optim::Optimizer& optimizer) {
  reading(path, [&] {
    auto archive = open_archive(path);
    torch::serialize::InputArchive opt_archive;
    const torch::Tensor bytes = optional_tensor(archive, "optimizer_bytes");
    if (bytes.defined()) {
      const CheckpointMeta meta = meta_from_archive(archive, path);
      SQ_CHECK(train_checksum(bytes, optional_tensor(archive, "torch_rng")) == meta.train_checksum,
               "checkpoint '" << path << "': its optimizer state does not match the checksum recorded when it was written");
      opt_archive.load_from(static_cast<const char*>(bytes.data_ptr()), static_cast<size_t>(bytes.numel()));
    } else {  // written before the optimizer was stored as bytes
      SQ_CHECK(archive.try_read("optimizer", opt_archive), "checkpoint '" << path << "' has no optimizer state");
    }
    optimizer.load(opt_archive);
    torch::Tensor rng;
    if (archive.try_read("torch_rng", rng)) {
      at::Generator gen = at::detail::getDefaultCPUGenerator();  // a handle to the global generator
      std::lock_guard<std::mutex> lock(gen.mutex());
      gen.set_state(rng);
    }
  });
}

uint64_t state_fingerprint(MobileURSONet& model, StateSet which) {
  Fnv1a h;
  auto add = [&](const torch::OrderedDict<std::string, torch::Tensor>& tensors) {
    for (const auto& p : tensors) {
      if (which == StateSet::QuantizerScales && !is_quantizer_state(p.key())) continue;
      const auto t = p.value().detach().to(torch::kCPU).contiguous();
      h.add(p.key());
      h.add(t.data_ptr(), t.numel() * t.element_size());
    }
  };
  add(model->named_parameters(true));
  if (which == StateSet::Everything) add(model->named_buffers(true));
  return h.value();
}

}  // namespace sq
