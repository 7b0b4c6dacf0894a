// State dicts from PyTorch: the dict read by models/torch_save, a state dict or a
// training checkpoint wrapping one, matched to a module by name.
#include "models/state_dict.h"

#include <torch/torch.h>

#include <sstream>

#include "io/torch_save.h"
#include "util/error.h"

namespace sq {

namespace {

bool holds_tensors(const TorchDict& d) {
  return !d.tensors.empty() && d.strings.empty() && d.dicts.empty() && d.others.empty();
}

}  // namespace

StateDict read_torch_state_dict(const std::string& path) {
  const TorchDict root = read_torch_dict(path);
  // A state dict, or a training checkpoint wrapping one under "state_dict" / "model".
  const TorchDict* dict = &root;
  if (!holds_tensors(root))
    for (const char* wrapper : {"state_dict", "model"}) {
      const TorchDict* w = root.dict_at(wrapper);
      if (w && holds_tensors(*w)) {
        dict = w;
        break;
      }
    }
  const char* expected = ", not a tensor (expected a state dict, or a dict with one under 'state_dict' or 'model')";
  for (const auto& kv : dict->strings) SQ_FAIL("'" << path << "': entry '" << kv.first << "' is a str" << expected);
  for (const auto& kv : dict->dicts) SQ_FAIL("'" << path << "': entry '" << kv.first << "' is a dict" << expected);
  for (const auto& [k, kind] : dict->others) SQ_FAIL("'" << path << "': entry '" << k << "' is a " << kind << expected);
  SQ_CHECK(!dict->tensors.empty(), "'" << path << "' holds an empty state dict");
  StateDict sd(dict->tensors.begin(), dict->tensors.end());

  // nn.DataParallel checkpoints prefix every key with "module.".
  const std::string dp = "module.";
  bool all_dp = true;
  for (const auto& kv : sd) all_dp = all_dp && kv.first.compare(0, dp.size(), dp) == 0;
  if (all_dp) {
    StateDict stripped;
    for (auto& kv : sd) stripped.emplace(kv.first.substr(dp.size()), kv.second);
    sd.swap(stripped);
  }
  return sd;
}

namespace {

std::string shape_text(const torch::Tensor& t) {
  std::ostringstream os;
  os << t.sizes();
  return os.str();
}

std::string list_keys(const std::vector<std::string>& keys, size_t max = 5) {
  std::ostringstream os;
  for (size_t k = 0; k < keys.size() && k < max; ++k) os << (k ? ", " : "") << "'" << keys[k] << "'";
  if (keys.size() > max) os << " and " << keys.size() - max << " more";
  return os.str();
}

}  // namespace

void require_complete(const LoadReport& report, const std::string& source) {
  SQ_CHECK(report.unexpected.empty(),
           "'" << source << "': unexpected key " << list_keys(report.unexpected)
               << " (not a parameter or buffer of the model; --partial skips such keys)");
  SQ_CHECK(report.missing.empty(),
           "'" << source << "': missing key " << list_keys(report.missing)
               << " (the model has it, the file does not; --partial keeps such tensors at their "
                  "initialization)");
}

LoadReport load_state_dict(torch::nn::Module& module, const StateDict& sd, bool partial,
                           const std::string& source) {
  std::vector<std::pair<std::string, torch::Tensor>> targets;
  for (auto& p : module.named_parameters()) targets.emplace_back(p.key(), p.value());
  for (auto& b : module.named_buffers()) targets.emplace_back(b.key(), b.value());

  LoadReport report;
  std::map<std::string, torch::Tensor> own;
  for (auto& [name, t] : targets) {
    own.emplace(name, t);
    auto it = sd.find(name);
    if (it == sd.end()) {
      report.missing.push_back(name);
      continue;
    }
    SQ_CHECK(it->second.sizes() == t.sizes(),
             "'" << source << "': '" << name << "' has shape " << shape_text(it->second)
                 << " but the model expects " << shape_text(t));
    SQ_CHECK(it->second.is_floating_point() == t.is_floating_point(),
             "'" << source << "': '" << name << "' is " << it->second.dtype()
                 << " but the model expects " << t.dtype());
  }
  for (const auto& kv : sd)
    if (!own.count(kv.first)) report.unexpected.push_back(kv.first);

  if (!partial) require_complete(report, source);

  torch::NoGradGuard no_grad;
  for (auto& [name, t] : targets) {
    auto it = sd.find(name);
    if (it == sd.end()) continue;
    t.copy_(it->second);
    report.loaded.push_back(name);
  }
  return report;
}

}  // namespace sq
