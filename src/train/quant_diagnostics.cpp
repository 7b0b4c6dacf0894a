#include "train/quant_diagnostics.h"

#include <torch/torch.h>

#include <array>
#include <cstdio>
#include <functional>
#include <map>
#include <nlohmann/json.hpp>
#include <set>
#include <sstream>

#include "quant/code_trace.h"
#include "quant/module_index.h"
#include "quant/quant_modules.h"
#include "train/divergence.h"
#include "util/error.h"

namespace sq {

bool QuantizerReport::heavy_clipping() const {
  return count > 0 && (high > kHeavyClipping || (is_signed && low > kHeavyClipping));
}

std::vector<std::string> QuantReport::warnings() const {
  std::vector<std::string> out;
  char buf[320];
  if (constant_output()) {
    std::snprintf(buf, sizeof buf,
                  "the backbone output is the same for all %d images: the model has collapsed to a constant "
                  "predictor (its metrics say nothing about the quantized network)", images);
    out.push_back(buf);
  }
  for (const auto& q : quantizers) {
    if (q.dead()) {
      std::snprintf(buf, sizeof buf, "quantizer %s is dead: all %lld codes are equal (scale %.4g, %d bits)", q.name.c_str(),
                    static_cast<long long>(q.count), q.scale, q.bits);
      out.push_back(buf);
    } else if (q.heavy_clipping()) {
      std::snprintf(buf, sizeof buf, "quantizer %s clips heavily: %.1f%% of codes at the top of the range, %.1f%% at the "
                    "bottom (scale %.4g, %d bits)", q.name.c_str(), 100 * q.high, 100 * q.low, q.scale, q.bits);
      out.push_back(buf);
    }
  }
  return out;
}

std::string QuantReport::to_text() const {
  std::ostringstream os;
  char buf[256];
  std::snprintf(buf, sizeof buf, "%-34s %4s %4s %10s %8s %8s %8s %8s\n", "activation quantizer", "bits", "sign", "scale",
                "low%", "high%", "zero%", "distinct");
  os << buf;
  for (const auto& q : quantizers) {
    std::snprintf(buf, sizeof buf, "%-34s %4d %4s %10.4g %8.3f %8.3f %8.2f %8d%s\n", q.name.c_str(), q.bits,
                  q.is_signed ? "s" : "u", q.scale, 100 * q.low, 100 * q.high, 100 * q.zeros, q.distinct,
                  q.dead() ? "  DEAD" : q.heavy_clipping() ? "  CLIPS" : "");
    os << buf;
  }
  std::snprintf(buf, sizeof buf, "\n%-34s %4s %14s\n", "layer weights", "bits", "rel. error");
  os << buf;
  for (const auto& w : weights) {
    std::snprintf(buf, sizeof buf, "%-34s %4d %14.4g\n", w.layer.c_str(), w.bits, w.relative_error);
    os << buf;
  }
  std::snprintf(buf, sizeof buf, "\n%d images, %d distinct backbone outputs\n", images, distinct_outputs);
  os << buf;
  return os.str();
}

nlohmann::json quant_report_to_json(const QuantReport& r) {
  nlohmann::json q = nlohmann::json::array(), w = nlohmann::json::array();
  for (const auto& x : r.quantizers)
    q.push_back({{"name", x.name}, {"bits", x.bits}, {"signed", x.is_signed}, {"scale", x.scale}, {"count", x.count},
                 {"low", x.low}, {"high", x.high}, {"zeros", x.zeros}, {"distinct", x.distinct}, {"dead", x.dead()},
                 {"heavy_clipping", x.heavy_clipping()}});
  for (const auto& x : r.weights) w.push_back({{"layer", x.layer}, {"bits", x.bits}, {"relative_error", x.relative_error}});
  return {{"images", r.images},           {"distinct_outputs", r.distinct_outputs},
          {"constant_output", r.constant_output()}, {"quantizers", q},
          {"weights", w},                 {"warnings", r.warnings()}};
}

QuantReport inspect_quantization(MobileURSONet& model, DataLoader& loader, int max_batches, const torch::Device& device) {
  SQ_CHECK(model->quantized(), "inspect: the model is Float32; there are no quantizers to inspect");
  torch::NoGradGuard no_grad;
  model->eval();
  std::map<const ActQuantizerImpl*, std::string> names;
  for (const auto& item : model->named_modules())
    if (auto* q = item.value()->as<ActQuantizerImpl>()) names[q] = item.key();
  std::map<std::string, const ActQuantizerImpl*> by_name;
  for (const auto& [q, n] : names) by_name[n] = q;
  // Codes lie in -128..255: a histogram per value gives every statistic.
  std::map<std::string, std::array<int64_t, 384>> hist;
  std::vector<std::string> order;
  std::set<size_t> outputs;
  QuantReport rep;
  ActQuantRecorder recorder(names);
  loader.start_epoch(0);
  Batch b;
  for (int k = 0; (max_batches <= 0 || k < max_batches) && loader.next(b); ++k) {
    const torch::Tensor out = model->backbone(b.images.to(device)).to(torch::kCPU, torch::kFloat32).contiguous();
    for (int64_t i = 0; i < out.size(0); ++i) {
      const auto row = out[i].contiguous();
      outputs.insert(std::hash<std::string>{}(std::string(reinterpret_cast<const char*>(row.data_ptr<float>()),
                                                          row.numel() * sizeof(float))));
    }
    rep.images += static_cast<int>(out.size(0));
    for (auto& v : recorder.take()) {
      auto [it, fresh] = hist.try_emplace(v.name);
      if (fresh) {
        it->second.fill(0);
        order.push_back(v.name);
      }
      const auto counts = torch::bincount(v.codes.flatten().to(torch::kInt64) + 128, {}, 384);
      const int64_t* c = counts.data_ptr<int64_t>();
      for (int j = 0; j < 384; ++j) it->second[j] += c[j];
    }
  }
  rep.distinct_outputs = static_cast<int>(outputs.size());
  for (const auto& name : order) {
    const std::string module = name.size() > 5 && name.compare(name.size() - 5, 5, ".proj") == 0 ? name.substr(0, name.size() - 5) : name;
    const ActQuantizerImpl* q = by_name.at(module);
    const auto& h = hist.at(name);
    QuantizerReport r;
    r.name = name;
    r.bits = q->options().bits;
    r.is_signed = q->options().is_signed;
    r.scale = q->scale_value();
    const IntRange range = q->range();
    for (int j = 0; j < 384; ++j) {
      r.count += h[j];
      r.distinct += h[j] > 0;
    }
    if (r.count > 0) {
      r.low = static_cast<double>(h[range.qmin + 128]) / r.count;
      r.high = static_cast<double>(h[range.qmax + 128]) / r.count;
      r.zeros = static_cast<double>(h[128]) / r.count;
    }
    rep.quantizers.push_back(r);
  }
  ModuleIndex idx(*model);
  for (const auto& l : model->table().layers()) {
    auto& conv = idx.get<QuantConv2dImpl>(l.name);
    const torch::Tensor w = conv.weight.detach();
    const double err = (conv.weight_quant->forward(w) - w).pow(2).sum().item<double>();
    rep.weights.push_back({l.name, conv.weight_quant->bits(), err / std::max(1e-30, w.pow(2).sum().item<double>())});
  }
  return rep;
}

std::string kept_state(const std::string& checkpoint) {
  return checkpoint.empty() ? "no checkpoint was written yet" : "'" + checkpoint + "' keeps the state before it";
}

void check_trainable_state(MobileURSONet& model, int epoch, const std::string& keeps) {
  torch::NoGradGuard g;
  constexpr double kScaleFloor = 1e-12;  // the quantizers' clamp
  const std::string when = "after epoch " + std::to_string(epoch);
  const auto diverged = [&](const std::string& tensor, const std::string& what) {
    throw TrainingDiverged(when + ": " + what + "; " + kept_state(keeps) + " (lower --lr)", epoch, tensor);
  };
  for (const auto& p : model->named_parameters(true)) {
    const auto& t = p.value();
    if (!torch::isfinite(t).all().item<bool>())
      diverged(p.key(), "parameter '" + p.key() + "' holds NaN or Inf");
    if (!is_quantizer_state(p.key())) continue;
    const double lowest = t.min().item<double>();
    std::ostringstream what;
    if (t.dim() == 0) {
      // A log-domain scale (quant/act_quantizer.h) stays above 0 but can still collapse.
      const double scale = t.scalar_type() == torch::kFloat64 ? torch::exp(t).to(torch::kFloat32).item<double>() : lowest;
      if (scale > kScaleFloor && std::isfinite(scale)) continue;
      what << "activation quantizer scale '" << p.key() << "' = " << scale << " reached "
           << (scale > kScaleFloor ? "infinity (every code would be 0)" : "its floor 1e-12 (every nonzero value would be clipped to the range's ends)");
    } else {
      if (lowest >= 0) continue;
      what << "weight quantizer scale '" << p.key() << "' has a negative channel (" << lowest << ")";
    }
    diverged(p.key(), what.str());
  }
}

}  // namespace sq
