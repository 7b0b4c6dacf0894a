#include "train/loss.h"

#include <torch/torch.h>

#include "util/error.h"

namespace sq {

PoseLoss pose_loss(const torch::Tensor& ori_logits, const torch::Tensor& soft_labels,
                   const torch::Tensor& pos_pred, const torch::Tensor& pos_true, double beta,
                   const torch::Tensor& usable_bins, const CrossProcessSum& batch_sum) {
  SQ_CHECK(ori_logits.dim() == 2 && soft_labels.sizes() == ori_logits.sizes(),
           "pose_loss: orientation logits " << ori_logits.sizes() << " and soft labels "
                                            << soft_labels.sizes() << " must both be [B, K]");
  SQ_CHECK(pos_pred.dim() == 2 && pos_pred.size(1) == 3 && pos_true.sizes() == pos_pred.sizes(),
           "pose_loss: predicted positions " << pos_pred.sizes() << " and true positions "
                                             << pos_true.sizes() << " must both be [B, 3]");
  SQ_CHECK(pos_pred.size(0) == ori_logits.size(0),
           "pose_loss: batch sizes differ: " << ori_logits.size(0) << " orientation logits, "
                                             << pos_pred.size(0) << " positions");

  torch::Tensor logits = ori_logits, labels = soft_labels.to(ori_logits.dtype());
  if (usable_bins.defined()) {
    // Selecting the usable columns (rather than filling the others with -inf) keeps
    // -inf out of the graph, so 0 * -inf can never make a NaN.
    torch::Tensor idx = usable_bins.scalar_type() == torch::kBool ? usable_bins.nonzero().squeeze(1)
                                                                  : usable_bins;
    SQ_CHECK(idx.dim() == 1 && idx.scalar_type() == torch::kLong,
             "pose_loss: usable_bins must be a [K] bool mask or a 1-D int64 index tensor");
    idx = idx.to(ori_logits.device());
    logits = logits.index_select(1, idx);
    labels = labels.index_select(1, idx);
  }
  const torch::Tensor ce = -(labels * torch::log_softmax(logits, 1)).sum(1).mean();
  if (batch_sum) {
    const auto sums = batch_sum(torch::stack({(pos_pred - pos_true).pow(2).sum(), pos_true.pow(2).sum()}));
    const torch::Tensor pos = (sums[0].clamp_min(1e-30) / sums[1]).sqrt();
    return {beta * ce + pos, ce, pos};
  }
  // Frobenius norm over the whole batch; its backward is 0 (not NaN) where P == T.
  const torch::Tensor pos = (pos_pred - pos_true).norm() / pos_true.norm();
  return {beta * ce + pos, ce, pos};
}

}  // namespace sq
