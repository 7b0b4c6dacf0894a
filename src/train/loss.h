// URSONet loss: L = beta * CE(soft labels, logits) + ||P - T||_F / ||T||_F over the batch.
//   CE = mean over the batch of -sum_i p_i log_softmax(logits)_i.
//   With `usable_bins` (OrientationBins::usable_indices(), or a [K] bool mask) the
//   log_softmax runs over those bins only — the same distribution decode() uses; the
//   other bins' logits get no gradient and their labels (0 for soft_labels()) are
//   ignored. Without it the softmax runs over all K bins.
//   With `batch_sum` (data parallel) the position term's two squared norms are summed
//   over every process: the term of the global batch, not a mean of per-rank ratios, so
//   that averaged gradients equal one process's with the global batch.
#pragma once

#include <torch/types.h>

#include "models/cross_process.h"

namespace sq {

struct PoseLoss {
  torch::Tensor total, orientation, position;
};

PoseLoss pose_loss(const torch::Tensor& ori_logits, const torch::Tensor& soft_labels,
                   const torch::Tensor& pos_pred, const torch::Tensor& pos_true, double beta = 1.0,
                   const torch::Tensor& usable_bins = {}, const CrossProcessSum& batch_sum = {});

}  // namespace sq
