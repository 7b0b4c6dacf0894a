// URSONet loss: L = beta * CE(soft labels, logits) + ||P - T||_F / ||T||_F over the batch.
#pragma once

#include <torch/types.h>

namespace sq {

struct PoseLoss {
  torch::Tensor total, orientation, position;
};

PoseLoss pose_loss(const torch::Tensor& ori_logits, const torch::Tensor& soft_labels,
                   const torch::Tensor& pos_pred, const torch::Tensor& pos_true, double beta = 1.0);

}  // namespace sq
