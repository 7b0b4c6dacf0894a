#include "train/evaluation.h"

#include <torch/torch.h>

#include <algorithm>
#include <filesystem>
#include <memory>

#include "quant/exact_evaluator.h"
#include "train/checkpoint.h"
#include "train/device.h"
#include "util/error.h"
#include "util/fs.h"

namespace fs = std::filesystem;

namespace sq {

Pose pose_from_row(const torch::Tensor& q, const torch::Tensor& t, int64_t i) {
  auto qa = q[i].to(torch::kFloat64).contiguous();
  auto ta = t[i].to(torch::kFloat64).contiguous();
  const double* qp = qa.data_ptr<double>();
  const double* tp = ta.data_ptr<double>();
  Pose p;
  p.q = Eigen::Quaterniond(qp[0], qp[1], qp[2], qp[3]);
  p.t = Eigen::Vector3d(tp[0], tp[1], tp[2]);
  return p;
}

MetricsAccumulator accumulate_metrics(MobileURSONet& model, DataLoader& loader, const OrientationBins& bins,
                                      const torch::Device& device, std::vector<Prediction>* predictions,
                                      const BackboneFn& backbone) {
  torch::NoGradGuard no_grad;
  model->eval();
  // A quantized model is evaluated by its one exact definition, never by the fake-quant
  // forward (quant/exact_evaluator.h): what the integer graph and the FPGA compute.
  std::unique_ptr<ExactEvaluator> exact;
  if (!backbone && model->quantized()) exact = std::make_unique<ExactEvaluator>(*model);
  MetricsAccumulator acc;
  loader.start_epoch(0);
  Batch b;
  while (loader.next(b)) {
    const auto images = b.images.to(device);
    auto [logits, pos] =
        model->heads(backbone ? backbone(images) : exact ? exact->features(images) : model->backbone(images));
    auto q_pred = bins.decode(logits.to(torch::kCPU));
    auto t_pred = pos.to(torch::kCPU);
    for (int64_t i = 0; i < q_pred.size(0); ++i) {
      Pose pred = pose_from_row(q_pred, t_pred, i);
      if (predictions) predictions->push_back({b.filenames[i], pred});
      // Unlabeled rows carry a zero quaternion; they are predicted, not scored.
      if (b.q[i].abs().sum().item<double>() > 0) acc.add(pred, pose_from_row(b.q, b.t, i));
    }
  }
  return acc;
}

PoseMetrics evaluate_checkpoint(const std::string& path, const std::vector<Sample>& samples, const Camera& camera,
                                const CheckpointEvalOptions& how, std::vector<Prediction>* predictions,
                                const BackboneFn& backbone) {
  LoadedCheckpoint loaded = load_checkpoint(path);
  LoaderOptions lo;
  lo.batch_size = how.batch;
  lo.image_size = ImageSize{loaded.meta.model.image_h, loaded.meta.model.image_w};
  lo.workers = how.workers;
  DataLoader loader(samples, camera, lo);
  const torch::Device device = parse_device(how.device);
  loaded.model->to(device);
  return evaluate(loaded.model, loader, OrientationBins(loaded.meta.model.ori_bins), device, predictions, backbone);
}

PoseMetrics evaluate(MobileURSONet& model, DataLoader& loader, const OrientationBins& bins,
                     const torch::Device& device, std::vector<Prediction>* predictions, const BackboneFn& backbone) {
  return accumulate_metrics(model, loader, bins, device, predictions, backbone).result();
}

ConstantPredictor fit_constant_predictor(const std::vector<Sample>& train) {
  SQ_CHECK(!train.empty(), "constant predictor: no training samples");
  ConstantPredictor p;
  p.pose.t.setZero();
  for (const auto& s : train) p.pose.t += s.pose.t;
  p.pose.t /= static_cast<double>(train.size());
  // Best training attitude under the mean geodesic error (subsampled for big sets).
  const size_t nc = std::min<size_t>(train.size(), 600), ne = std::min<size_t>(train.size(), 4000);
  double best = 1e300;
  for (size_t ci = 0; ci < nc; ++ci) {
    const auto& cand = train[ci * train.size() / nc].pose.q;
    double sum = 0;
    for (size_t ei = 0; ei < ne; ++ei) sum += quat_angle(cand, train[ei * train.size() / ne].pose.q);
    if (sum < best) {
      best = sum;
      p.pose.q = cand;
    }
  }
  return p;
}

PoseMetrics evaluate_constant(const ConstantPredictor& p, const std::vector<Sample>& samples) {
  MetricsAccumulator acc;
  for (const auto& s : samples)
    if (s.has_label) acc.add(p.pose, s.pose);
  return acc.result();
}

std::vector<Sample> samples_for_split(const Dataset& ds, const std::string& checkpoint_path,
                                      const std::string& split) {
  if (split == "test") return ds.test;
  if (split == "real_test") return ds.real_test;
  SQ_CHECK(split == "val" || split == "train", "--split '" << split << "': allowed: val, train, test, real_test");
  const std::string split_json = (fs::path(checkpoint_path).parent_path() / "split.json").string();
  Split s = file_exists(split_json) ? split_from_json(read_json_file(split_json), ds, split_json) : make_split(ds);
  return split == "val" ? s.val : s.train;
}

}  // namespace sq
