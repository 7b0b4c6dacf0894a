#include "train/checkpoint.h"

#include <torch/torch.h>

#include <map>
#include <tuple>

#include "models/state_dict.h"
#include "io/torch_save.h"
#include "quant/quant_modules.h"
#include "quant/quantized_ursonet.h"
#include "util/checksum.h"
#include "util/error.h"
#include "util/fs.h"
#include "util/strings.h"

namespace sq {

namespace {

// Format 2: a torch.save dict {"meta": JSON text, "model": state dict, "optimizer":
// {"<group>.<index>.momentum_buffer": tensor}, "torch_rng": tensor}, read by the bounded
// reader of models/torch_save. Format 1 (a libtorch OutputArchive, TorchScript inside)
// is still read by the same reader, which takes its `__torch__.Module` objects as dicts
// and never runs libtorch's TorchScript loader.
// Format 3 holds a learned activation scale as its log ("X.log_scale", float64); formats
// 1 and 2 held the raw float32 scale ("X.scale"), converted once on load.
constexpr const char* kFormat = "spacequant.checkpoint/3";
constexpr const char* kFormatV2 = "spacequant.checkpoint/2";
constexpr const char* kFormatV1 = "spacequant.checkpoint/1";

nlohmann::json meta_to_json(const CheckpointMeta& m, uint64_t weights, const std::string& train) {
  return {{"format", kFormat},
          {"model", model_config_to_json(m.model)},
          {"bits", m.bits},
          {"epoch", m.epoch},
          {"train_state", m.train_state},
          {"weights_fnv1a", hex64(weights)},
          {"train_fnv1a", train}};
}

// What "train_fnv1a" covers: the optimizer's state and the RNG, so a corrupted momentum
// buffer is found like a corrupted weight. Format 2: names and bytes of the momentum
// buffers in key order, then the RNG state; format 1: its optimizer archive's bytes
// ("optimizer_bytes"), then the RNG state.
void add_bytes(Fnv1a& h, const torch::Tensor& t) {
  if (t.defined()) h.add(t.data_ptr(), t.numel() * t.element_size());
}

std::string train_checksum(const std::map<std::string, torch::Tensor>& momentum, const torch::Tensor& rng) {
  Fnv1a h;
  for (const auto& [key, t] : momentum) {
    h.add(key);
    add_bytes(h, t.contiguous());
  }
  add_bytes(h, rng);
  return h.hex();
}

std::string train_checksum_v1(const torch::Tensor& optimizer_bytes, const torch::Tensor& rng) {
  Fnv1a h;
  add_bytes(h, optimizer_bytes);
  add_bytes(h, rng);
  return h.hex();
}

const torch::Tensor* find_tensor(const TorchDict& d, const std::string& key) {
  auto it = d.tensors.find(key);
  return it == d.tensors.end() ? nullptr : &it->second;
}

torch::Tensor tensor_or_none(const TorchDict& d, const std::string& key) {
  const torch::Tensor* t = find_tensor(d, key);
  return t ? *t : torch::Tensor();
}

std::string momentum_key(size_t group, size_t index) {
  return std::to_string(group) + "." + std::to_string(index) + ".momentum_buffer";
}

std::string state_key(const torch::Tensor& p) { return c10::guts::to_string(p.unsafeGetTensorImpl()); }

// A checkpoint file, read once: its dict and its meta.
struct CheckpointFile {
  std::string path;
  TorchDict root;
  CheckpointMeta meta;
  bool v1 = false;
};

CheckpointFile read_file(const std::string& path) {
  SQ_CHECK(file_exists(path), "checkpoint '" << path << "' does not exist");
  CheckpointFile f;
  f.path = path;
  TorchReadOptions o;
  o.what = "checkpoint";
  o.libtorch_modules = true;
  f.root = read_torch_dict(path, o);
  auto meta = f.root.strings.find("meta");
  SQ_CHECK(meta != f.root.strings.end(),
           "checkpoint '" << path << "' has no 'meta' record: not a spacequant checkpoint"
                          << " (PyTorch state dicts are converted with `spacequant import`)");
  nlohmann::json j;
  try {
    j = nlohmann::json::parse(meta->second);
  } catch (const nlohmann::json::exception& e) {
    SQ_FAIL("checkpoint '" << path << "': malformed meta record: " << e.what());
  }
  SQ_CHECK(j.is_object(), "checkpoint '" << path << "': the meta record is not a JSON object");
  const std::string format = j.value("format", "");
  SQ_CHECK(format == kFormat || format == kFormatV2 || format == kFormatV1,
           "checkpoint '" << path << "': format '" << format.substr(0, 80) << "', expected '" << kFormat << "' (or '"
                          << kFormatV2 << "', '" << kFormatV1 << "')");
  f.v1 = format == kFormatV1;
  try {
    CheckpointMeta& m = f.meta;
    m.model = model_config_from_json(j.at("model"), path + ": model");
    m.bits = j.value("bits", nlohmann::json());
    m.epoch = j.value("epoch", 0);
    m.train_state = j.value("train_state", nlohmann::json());
    m.weights_checksum = j.value("weights_fnv1a", "");
    m.train_checksum = j.value("train_fnv1a", "");
    m.format = format;
  } catch (const nlohmann::json::exception& e) {
    SQ_FAIL("checkpoint '" << path << "': malformed meta record: " << e.what());
  }
  return f;
}

// Format 1 kept SGD's state as libtorch's optimizer archive: "state/<tensor address>"
// holds a momentum buffer, "param_groups/<g>" lists its parameters' addresses in order.
std::map<std::string, torch::Tensor> momentum_v1(const TorchDict& opt, const std::string& path) {
  std::map<std::string, torch::Tensor> out;
  const TorchDict* state = opt.dict_at("state");
  const TorchDict* groups = opt.dict_at("param_groups");
  SQ_CHECK(state && groups, "checkpoint '" << path << "': its optimizer state has no 'state' or 'param_groups'");
  for (int g = 0;; ++g) {
    auto group = groups->dicts.find("param_groups/" + std::to_string(g));
    if (group == groups->dicts.end()) break;
    for (int i = 0;; ++i) {
      auto key = group->second.strings.find("params/" + std::to_string(i));
      if (key == group->second.strings.end()) break;
      auto param = state->dicts.find(key->second);
      if (param == state->dicts.end()) continue;  // no step taken for it yet
      if (const torch::Tensor* buf = find_tensor(param->second, "momentum_buffer"))
        out.emplace(momentum_key(g, i), *buf);
    }
  }
  return out;
}

// The recorded training checksum against the optimizer and RNG records as they are in
// the file (format 1: its optimizer archive's bytes, not parsed here).
void check_train_checksum(const CheckpointFile& f) {
  if (f.meta.train_checksum.empty()) return;  // written before the checksum
  const torch::Tensor rng = tensor_or_none(f.root, "torch_rng");
  std::string actual;
  if (!f.v1) {
    const TorchDict* opt = f.root.dict_at("optimizer");
    actual = train_checksum(opt ? opt->tensors : std::map<std::string, torch::Tensor>{}, rng);
  } else {
    actual = train_checksum_v1(tensor_or_none(f.root, "optimizer_bytes"), rng);
  }
  SQ_CHECK(actual == f.meta.train_checksum,
           "checkpoint '" << f.path << "': its training state (optimizer, RNG) does not match the checksum "
                          << "recorded when it was written (" << actual << ", recorded " << f.meta.train_checksum
                          << "): the file changed after writing; use another checkpoint or retrain");
}

// The momentum buffers by momentum_key(group, index), checked against the training
// checksum recorded with them.
std::map<std::string, torch::Tensor> read_momentum(const CheckpointFile& f) {
  check_train_checksum(f);
  if (!f.v1) {
    const TorchDict* opt = f.root.dict_at("optimizer");
    return opt ? opt->tensors : std::map<std::string, torch::Tensor>{};
  }
  if (const torch::Tensor* bytes = find_tensor(f.root, "optimizer_bytes")) {
    const torch::Tensor b = bytes->contiguous();
    TorchReadOptions o;
    o.what = "checkpoint";
    o.libtorch_modules = true;
    const std::string archive(static_cast<const char*>(b.data_ptr()), static_cast<size_t>(b.numel()));
    return momentum_v1(read_torch_dict_bytes(archive, f.path + " (its optimizer state)", o), f.path);
  }
  if (const TorchDict* opt = f.root.dict_at("optimizer")) return momentum_v1(*opt, f.path);
  return {};
}

}  // namespace

void save_checkpoint(const std::string& path, MobileURSONet& model, const CheckpointMeta& meta,
                     torch::optim::Optimizer* optimizer) {
  TorchDict root;
  TorchDict& weights = root.dicts["model"];
  for (const auto& p : model->named_parameters(true)) weights.tensors.emplace(p.key(), p.value());
  for (const auto& b : model->named_buffers(true)) weights.tensors.emplace(b.key(), b.value());
  std::map<std::string, torch::Tensor> momentum;
  if (optimizer) {
    auto& state = optimizer->state();
    const auto& groups = optimizer->param_groups();
    for (size_t g = 0; g < groups.size(); ++g)
      for (size_t i = 0; i < groups[g].params().size(); ++i) {
        auto it = state.find(state_key(groups[g].params()[i]));
        if (it == state.end()) continue;
        auto* sgd = dynamic_cast<torch::optim::SGDParamState*>(it->second.get());
        SQ_CHECK(sgd != nullptr, "cannot write checkpoint '" << path << "': only SGD's optimizer state is saved");
        if (sgd->momentum_buffer().defined())
          momentum.emplace(momentum_key(g, i), sgd->momentum_buffer().detach().to(torch::kCPU).contiguous());
      }
    root.dicts["optimizer"].tensors = momentum;
  }
  CheckpointMeta m = meta;
  m.bits = model_bits(*model).to_json();  // the model's own bit widths, whatever the caller passed
  // The generator state makes dropout (and anything else drawing from torch's RNG)
  // continue exactly on --resume.
  const torch::Tensor rng = at::detail::getDefaultCPUGenerator().get_state();
  root.tensors.emplace("torch_rng", rng);
  root.strings.emplace(
      "meta", meta_to_json(m, state_fingerprint(model, StateSet::Everything), train_checksum(momentum, rng)).dump());
  try {
    write_torch_dict(path, root);
  } catch (const c10::Error& e) {
    SQ_FAIL("cannot write checkpoint '" << path << "': " << e.what_without_backtrace());
  }
}

CheckpointMeta read_checkpoint_meta(const std::string& path) { return read_file(path).meta; }

LoadedCheckpoint load_checkpoint(const std::string& path, int input_h, int input_w) {
  const CheckpointFile f = read_file(path);
  LoadedCheckpoint out;
  out.meta = f.meta;
  out.meta.model = at_input_size(out.meta.model, input_h, input_w, path + " at the input size asked for");
  // The bit widths recorded with the weights rebuild the same (quantized) model.
  out.model = make_ursonet(out.meta.model,
                            BitWidthConfig::from_json(out.meta.bits, LayerTable::build(out.meta.model), path + ": bits"));
  const TorchDict* weights = f.root.dict_at("model");
  SQ_CHECK(weights, "checkpoint '" << path << "' has no model weights");
  StateDict state = weights->flat_tensors();
  const StateDict raw_scales = convert_raw_act_scales(*out.model, state);
  for (const auto& [key, t] : raw_scales) out.converted.push_back(key);
  const LoadReport report = load_state_dict(*out.model, state, true, "checkpoint '" + path + "'");
  SQ_CHECK(report.missing.empty() && report.unexpected.empty(),
           "checkpoint '" << path << "': weights do not match its model config ("
                          << (report.missing.empty() ? "" : "missing '" + report.missing[0] + "'")
                          << (report.missing.empty() || report.unexpected.empty() ? "" : ", ")
                          << (report.unexpected.empty() ? "" : "unexpected '" + report.unexpected[0] + "'") << ")");
  // Checkpoints written before the checksum have none; every later one must match it.
  if (!out.meta.weights_checksum.empty()) {
    const std::string actual = hex64(state_fingerprint(out.model, StateSet::Everything, &raw_scales));
    SQ_CHECK(actual == out.meta.weights_checksum,
             "checkpoint '" << path << "': its weights do not match the checksum recorded when it was written ("
                            << actual << ", recorded " << out.meta.weights_checksum
                            << "): the file changed after writing; use another checkpoint or retrain");
  }
  check_train_checksum(f);  // a damaged training state is found by every load
  return out;
}

void load_optimizer_state(const std::string& path, torch::optim::Optimizer& optimizer) {
  const CheckpointFile f = read_file(path);
  const std::map<std::string, torch::Tensor> momentum = read_momentum(f);
  SQ_CHECK(f.root.dict_at("optimizer") || f.root.tensors.count("optimizer_bytes"),
           "checkpoint '" << path << "' has no optimizer state");
  auto& state = optimizer.state();
  const auto& groups = optimizer.param_groups();
  size_t used = 0;
  for (size_t g = 0; g < groups.size(); ++g)
    for (size_t i = 0; i < groups[g].params().size(); ++i) {
      const torch::Tensor& p = groups[g].params()[i];
      auto it = momentum.find(momentum_key(g, i));
      if (it == momentum.end()) continue;
      SQ_CHECK(it->second.sizes() == p.sizes(),
               "checkpoint '" << path << "': momentum buffer " << it->first << " has shape " << it->second.sizes()
                              << ", its parameter " << p.sizes());
      auto s = std::make_unique<torch::optim::SGDParamState>();
      torch::Tensor buffer = it->second.to(p.options()).clone();
      // A raw scale's momentum (format 2, float32) onto its log-domain parameter (float64):
      // u's gradient is s's divided by s (quant/act_quantizer.h), so m_u = m_s / s.
      if (p.dim() == 0 && p.scalar_type() == torch::kFloat64 && it->second.scalar_type() == torch::kFloat32)
        buffer.div_(torch::exp(p.detach()));
      s->momentum_buffer(buffer);
      state[state_key(p)] = std::move(s);
      ++used;
    }
  SQ_CHECK(used == momentum.size(), "checkpoint '" << path << "': " << momentum.size() - used
                                                   << " momentum buffers belong to no parameter of the optimizer");
  if (const torch::Tensor* rng = find_tensor(f.root, "torch_rng")) {
    at::Generator gen = at::detail::getDefaultCPUGenerator();  // a handle to the global generator
    std::lock_guard<std::mutex> lock(gen.mutex());
    gen.set_state(*rng);
  }
}

uint64_t state_fingerprint(MobileURSONet& model, StateSet which, const StateDict* raw_scales) {
  Fnv1a h;
  auto add = [&](const torch::OrderedDict<std::string, torch::Tensor>& tensors) {
    for (const auto& p : tensors) {
      if (which == StateSet::QuantizerScales && !is_quantizer_state(p.key())) continue;
      std::string key = p.key();
      torch::Tensor t = p.value();
      if (raw_scales && ends_with(key, ".log_scale")) {  // as it was written, before the conversion
        auto raw = raw_scales->find(key.substr(0, key.size() - 9) + "scale");
        if (raw != raw_scales->end()) std::tie(key, t) = *raw;
      }
      t = t.detach().to(torch::kCPU).contiguous();
      h.add(key);
      h.add(t.data_ptr(), t.numel() * t.element_size());
    }
  };
  add(model->named_parameters(true));
  if (which == StateSet::Everything) add(model->named_buffers(true));
  return h.value();
}

}  // namespace sq
