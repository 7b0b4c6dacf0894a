#include "sensitivity/methods.h"

#include <torch/torch.h>

#include <cmath>
#include <cstdio>

#include "quant/fake_quant.h"
#include "quant/module_index.h"
#include "quant/quant_modules.h"
#include "quant/quantized_ursonet.h"
#include "quant/weight_quantizer.h"
#include "train/checkpoint.h"
#include "train/loss.h"
#include "train/device.h"
#include "train/evaluation.h"
#include "train/initialization.h"
#include "train/trainer.h"
#include "util/error.h"

namespace sq {

namespace {

ModelConfig model_of(const EstimatorConfig& c, const CheckpointMeta& meta) {
  ModelConfig m = meta.model;
  if (c.model.image_h > 0 && c.model.image_w > 0) {
    m.image_h = c.model.image_h;
    m.image_w = c.model.image_w;
  }
  return m;
}

LoaderOptions loader_options(const EstimatorConfig& c, const ModelConfig& m, bool shuffle, uint64_t seed) {
  LoaderOptions o;
  o.batch_size = c.batch;
  o.image_size = ImageSize{m.image_h, m.image_w};
  o.workers = c.workers;
  o.shuffle = shuffle;
  o.seed = seed;
  return o;
}

// Mean pose loss over a loader (the model's forward, eval mode, no augmentation).
double validation_loss(MobileURSONet& model, DataLoader& loader, const OrientationBins& bins,
                       const torch::Device& device) {
  torch::NoGradGuard no_grad;
  model->eval();
  double sum = 0;
  int64_t n = 0;
  loader.start_epoch(0);
  Batch b;
  while (loader.next(b)) {
    auto [logits, pos] = model->forward(b.images.to(device));
    const auto loss = pose_loss(logits, bins.soft_labels(b.q).to(device), pos, b.t.to(device), 1.0, bins.usable_indices());
    sum += loss.total.item<double>() * b.images.size(0);
    n += b.images.size(0);
  }
  return n ? sum / n : 0.0;
}

std::vector<SyncableBatchNorm2dImpl*> batch_norms(torch::nn::Module& model) {
  std::vector<SyncableBatchNorm2dImpl*> out;
  for (const auto& m : model.modules(false))
    if (auto* bn = m->as<SyncableBatchNorm2dImpl>()) out.push_back(bn);
  return out;
}

// AdaBN-style re-estimation: running statistics as the cumulative average of the batch
// statistics over the loader's first `images` images, in training mode (fake quant on).
void reestimate_batch_norm(MobileURSONet& model, DataLoader& loader, int images, const torch::Device& device) {
  torch::NoGradGuard no_grad;
  const auto bns = batch_norms(*model);
  for (auto* bn : bns) {
    bn->reset_running_stats();
    bn->options.momentum(c10::nullopt);
  }
  model->train();
  loader.start_epoch(0);
  Batch b;
  for (int seen = 0; seen < images && loader.next(b); seen += static_cast<int>(b.images.size(0)))
    model->backbone(b.images.to(device));
  for (auto* bn : bns) bn->options.momentum(0.1);
  model->eval();
}

void fill_metrics(SweepRow& row, const PoseMetrics& m) {
  row.esa_score = m.esa_score;
  row.e_q_deg = m.e_q_deg;
  row.e_t_m = m.e_t_m;
}

}  // namespace

std::vector<std::vector<double>> hutchinson_samples(const std::function<torch::Tensor()>& loss,
                                                    const std::vector<torch::Tensor>& params, int samples) {
  std::vector<std::vector<double>> out(params.size());
  for (int s = 0; s < samples; ++s) {
    const torch::Tensor l = loss();
    const auto grads = torch::autograd::grad({l}, params, {}, /*retain_graph=*/true, /*create_graph=*/true);
    std::vector<torch::Tensor> v;
    torch::Tensor dot = torch::zeros({}, l.options());
    for (size_t i = 0; i < params.size(); ++i) {
      v.push_back(torch::randint(0, 2, params[i].sizes(), params[i].options()) * 2 - 1);
      dot = dot + (grads[i] * v[i]).sum();
    }
    const auto hv = torch::autograd::grad({dot}, params, {}, /*retain_graph=*/false, /*create_graph=*/false,
                                          /*allow_unused=*/true);
    for (size_t i = 0; i < params.size(); ++i)
      out[i].push_back(hv[i].defined() ? (hv[i] * v[i]).sum().item<double>() : 0.0);
  }
  return out;
}

// The int8 model every probe (and hessian-int8) starts from: the checkpoint's weights and
// quantizer states, or a Float32 init calibrated to int8 first, as QAT would.
MobileURSONet quantized_reference(const EstimatorConfig& c, const BitWidthConfig& base, const Dataset& ds,
                                  const Split& split, const ModelConfig& model, const torch::Device& device) {
  LoadedCheckpoint init = load_checkpoint(c.init);
  MobileURSONet ref = make_ursonet(model, base);
  const bool scales = copy_weights(ref, init.model, c.init, QuantizerStates::Always);
  ref->to(device);
  if (!scales) {
    DataLoader calib(split.train, ds.camera, loader_options(c, model, false, c.split_seed));
    calibrate_quantizers(ref, calib, c.calib_steps, device);
  }
  return ref;
}

struct PtqProbe::Impl {
  EstimatorConfig c;
  Dataset ds;
  Split split;
  ModelConfig model;
  torch::Device device{torch::kCPU};
  SweepMethod method = SweepMethod::Ptq;
  MobileURSONet reference{nullptr};  // the int8 model every probe starts from
  std::unique_ptr<DataLoader> val;
};

PtqProbe::PtqProbe(const EstimatorConfig& c, const BitWidthConfig& base, SweepMethod method)
    : impl_(std::make_unique<Impl>()) {
  SQ_CHECK(method == SweepMethod::Ptq || method == SweepMethod::PtqRaw,
           "PtqProbe: method " << sweep_method_name(method) << " is not a post-training probe");
  Impl& m = *impl_;
  m.c = c;
  m.method = method;
  m.ds = open_dataset(c.data);
  m.split = make_split(m.ds, c.split_seed);
  m.device = parse_device(c.device);
  m.model = model_of(c, read_checkpoint_meta(c.init));
  m.reference = quantized_reference(c, base, m.ds, m.split, m.model, m.device);
  m.val = std::make_unique<DataLoader>(m.split.val, m.ds.camera, loader_options(c, m.model, false, 0));
}

PtqProbe::~PtqProbe() = default;

SweepRow PtqProbe::measure(SweepRow row, const BitWidthConfig& bits) {
  Impl& m = *impl_;
  MobileURSONet model = make_ursonet(m.model, bits);
  copy_weights(model, m.reference, m.c.init, QuantizerStates::Always);
  model->to(m.device);
  {
    // A lowered activation keeps its clipping range: the scale grows by qmax_ref / qmax.
    torch::NoGradGuard g;
    ModuleIndex idx(*model);
    for (const auto& l : model->table().layers()) {
      if (l.role == LayerRole::Project) continue;  // its output goes to the shared quantizer
      const int ref_bits = model_bits(*m.reference).layer(l.index).act_bits, new_bits = bits.layer(l.index).act_bits;
      if (ref_bits == new_bits) continue;
      auto& q = idx.get<ActQuantizerImpl>(act_quant_name(l));
      q.set_scale(q.scale_value() * ((1 << ref_bits) - 1.0) / ((1 << new_bits) - 1.0));
    }
  }
  DataLoader subset(m.split.train, m.ds.camera,
                    loader_options(m.c, m.model, true, m.c.split_seed + 7919 * (row.repeat + 1)));
  if (m.method == SweepMethod::Ptq) reestimate_batch_norm(model, subset, m.c.ptq_images, m.device);
  const OrientationBins bins(m.model.ori_bins);
  fill_metrics(row, evaluate(model, *m.val, bins, m.device));
  row.val_loss = validation_loss(model, *m.val, bins, m.device);
  row.method = sweep_method_name(m.method);
  row.epochs = 0;
  return row;
}

double quantization_error(const torch::Tensor& w, int bits, bool rescaled) {
  torch::NoGradGuard no_grad;
  const int64_t channels = w.size(0);
  if (!rescaled) {
    WeightQuantizerImpl q(WeightQuantOptions{bits}, channels);
    return (q.forward(w) - w).pow(2).sum().item<double>();
  }
  // From the int8 point to alpha_c Q_b(W_c) with the best alpha_c per output channel
  // (the rescale batch norm absorbs): ||r||^2 - (r.q)^2 / ||q||^2 per channel.
  WeightQuantizerImpl q8(WeightQuantOptions{8}, channels), qb(WeightQuantOptions{bits}, channels);
  const auto r = q8.forward(w).reshape({channels, -1}).to(torch::kDouble);
  const auto q = qb.forward(w).reshape({channels, -1}).to(torch::kDouble);
  const auto rr = r.pow(2).sum(1), rq = (r * q).sum(1), qq = q.pow(2).sum(1);
  const auto left = torch::where(qq > 0, rr - rq.pow(2) / qq.clamp_min(1e-300), rr).clamp_min(0);
  return left.sum().item<double>();
}

std::vector<SweepRow> hessian_rows(const EstimatorConfig& c, SweepMethod method, const std::vector<int>& layers,
                                   int probe_bits, const std::string& base, int repeat, SweepRow* baseline) {
  SQ_CHECK(predicts_loss(method), "hessian_rows: method " << sweep_method_name(method) << " is not a Hessian method");
  SQ_CHECK(c.hessian_samples >= 2, "--hessian-samples " << c.hessian_samples << ": at least 2 (the standard error needs two)");
  const bool int8 = method == SweepMethod::HessianInt8;
  const Dataset ds = open_dataset(c.data);
  const Split split = make_split(ds, c.split_seed);
  const torch::Device device = parse_device(c.device);
  const ModelConfig mc = model_of(c, read_checkpoint_meta(c.init));
  MobileURSONet model{nullptr};
  if (int8) {
    model = quantized_reference(c, BitWidthConfig::load(base, LayerTable::build(mc)), ds, split, mc, device);
  } else {  // Float32: the Hessian of the unquantized loss, as HAWQ's
    LoadedCheckpoint init = load_checkpoint(c.init);
    model = MobileURSONet(mc);
    copy_weights(model, init.model, c.init, QuantizerStates::IfSameBits);
    model->to(device);
  }
  model->eval();
  // The fake quantizers as libtorch ops, so that double backward passes through them.
  TwiceDifferentiableQuant differentiable;
  const LayerTable& table = model->table();
  std::vector<torch::Tensor> weights;
  const auto params = model->named_parameters(true);  // find() points into this dict: keep it alive
  for (const auto& l : table.layers()) {
    auto* w = params.find(l.name + ".weight");
    SQ_CHECK(w != nullptr, "the model has no parameter '" << l.name << ".weight'");
    weights.push_back(*w);
  }
  const OrientationBins bins(mc.ori_bins);
  // Repeat r draws other batches and other Rademacher vectors (repeat 0 as it always was).
  DataLoader loader(split.train, ds.camera, loader_options(c, mc, true, c.split_seed + 104729 + 7919 * repeat));
  torch::manual_seed(c.split_seed + repeat);
  int epoch = 0;
  auto batch_loss = [&] {
    Batch b;
    if (!loader.next(b)) {
      loader.start_epoch(epoch++);
      SQ_CHECK(loader.next(b), "hessian: the training split of '" << c.data << "' is empty");
    }
    auto [logits, pos] = model->forward(b.images.to(device));
    return pose_loss(logits, bins.soft_labels(b.q).to(device), pos, b.t.to(device), 1.0, bins.usable_indices()).total;
  };
  const auto samples = hutchinson_samples(batch_loss, weights, c.hessian_samples);
  std::vector<SweepRow> rows;
  torch::NoGradGuard no_grad;
  for (int li : layers) {
    const LayerInfo& l = table.at(li);
    const auto& x = samples[li];
    double mean = 0, var = 0;
    for (double v : x) mean += v / x.size();
    for (double v : x) var += (v - mean) * (v - mean) / (x.size() - 1);
    const double per_weight = mean / static_cast<double>(l.params), per_weight_se = std::sqrt(var / x.size()) / l.params;
    SweepRow r;
    r.layer = l.index;
    r.name = l.name;
    r.role = layer_role_name(l.role);
    r.params = l.params;
    r.macs = l.macs;
    r.probe = "weight:" + std::to_string(probe_bits);
    r.base = base;
    r.method = sweep_method_name(method);
    r.repeat = repeat;
    for (int bits = 1; bits <= 8; ++bits) {
      const double err = quantization_error(weights[li], bits, int8);
      r.predicted_delta[bits] = per_weight * err;
      if (bits == probe_bits) r.delta_std = per_weight_se * err;
    }
    r.epochs = 0;
    rows.push_back(r);
  }
  if (baseline) {
    DataLoader val(split.val, ds.camera, loader_options(c, mc, false, 0));
    baseline->method = sweep_method_name(method);
    baseline->base = base;
    fill_metrics(*baseline, evaluate(model, val, bins, device));
    baseline->val_loss = validation_loss(model, val, bins, device);
  }
  return rows;
}

}  // namespace sq
