#include "seu/pose_readout.h"

#include <torch/torch.h>

#include <cmath>

#include "train/metrics.h"
#include "train/evaluation.h"
#include "util/error.h"

namespace sq {

namespace {

torch::Tensor linear_tensor(const std::vector<float>& v, std::vector<int64_t> shape) {
  return torch::tensor(v, torch::kFloat32).reshape(shape);
}

int orientation_bins_of(const ExportGraph& g) {
  const int64_t k = g.heads.ori.out;
  const int n = static_cast<int>(std::lround(std::cbrt(static_cast<double>(k))));
  SQ_CHECK(n >= 2 && static_cast<int64_t>(n) * n * n == k,
           "seu: the orientation head has " << k << " outputs, not N^3 bins");
  return n;
}

}  // namespace

PoseReadout::PoseReadout(const ExportGraph& g)
    : scale_(g.value(g.output).scale), bins_(orientation_bins_of(g)) {
  const HeadsSpec& h = g.heads;
  SQ_CHECK(h.pos.out == 3 && h.pos.in > 0 && h.ori.in == h.pos.in,
           "seu: the export has no float heads (exported with --backbone-only?): poses need them");
  pos_w_ = linear_tensor(h.pos.weight, {h.pos.out, h.pos.in});
  pos_b_ = linear_tensor(h.pos.bias, {h.pos.out});
  ori_w_ = linear_tensor(h.ori.weight, {h.ori.out, h.ori.in});
  ori_b_ = linear_tensor(h.ori.bias, {h.ori.out});
}

std::vector<Pose> PoseReadout::poses(const torch::Tensor& codes) const {
  torch::NoGradGuard no_grad;
  const torch::Tensor f = (codes.to(torch::kFloat32) * static_cast<float>(scale_)).mean({2, 3});
  const torch::Tensor t = torch::linear(f, pos_w_, pos_b_).to(torch::kFloat64).contiguous();
  const torch::Tensor q = bins_.decode(torch::linear(f, ori_w_, ori_b_)).contiguous();
  std::vector<Pose> out;
  for (int64_t i = 0; i < codes.size(0); ++i) out.push_back(pose_from_row(q, t, i));
  return out;
}

double esa_terms(const Pose& predicted, const Pose& truth) {
  MetricsAccumulator one;  // the metrics' own formula, on one image
  one.add(predicted, truth);
  return one.result().esa_score;
}

}  // namespace sq
