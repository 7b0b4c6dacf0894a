// Poses from the integer design's output codes, with the float heads the export carries
// (ExportGraph::heads): features = codes * scale (float32, as the fake-quant backbone's
// output), global average pooling, the position Linear and the orientation Linear,
// decoded by the soft-classification bins (N^3 = the orientation head's outputs). The
// same steps eval --engine int takes after the backbone, from the export alone.
#pragma once

#include <torch/types.h>

#include <vector>

#include "data/pose.h"
#include "export/ir/graph.h"
#include "train/orientation.h"

namespace sq {

class PoseReadout {
 public:
  explicit PoseReadout(const ExportGraph& streamlined);
  // codes [B, C, h, w] (any float dtype / memory format) -> one pose per image.
  std::vector<Pose> poses(const torch::Tensor& codes) const;

 private:
  double scale_;
  torch::Tensor pos_w_, pos_b_, ori_w_, ori_b_;
  OrientationBins bins_;
};

// One image's ESA score terms: e_q (rad) + ||t - t^|| / ||t||; ESA over images is their mean.
double esa_terms(const Pose& predicted, const Pose& truth);

}  // namespace sq
