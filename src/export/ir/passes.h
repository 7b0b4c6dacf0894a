// The passes that take the export graph from the model's Brevitas-style form to FINN's
// streamlined integer form, in this order (streamline() runs them all):
//   1. fold_batchnorm:        Conv -> BatchNorm -> Quant becomes Conv (integer codes)
//                             -> MultiThreshold carrying the requantizer
//                             a_c = s_in s_w,c gamma_c / sqrt(var_c + eps),
//                             b_c = beta_c - mean_c gamma_c / sqrt(var_c + eps);
//   2. requant_to_thresholds: a Quant of integer codes (a shared quantizer after a
//                             residual add) becomes a MultiThreshold with a = s_in, b = 0;
//   3. infer_datatypes:       every value's INT/UINT type: the input quantizer's codes,
//                             each conv's exact accumulator type, threshold outputs,
//                             and add outputs (one bit more: INT5 from two INT4);
//   4. compute_thresholds:    each MultiThreshold's integer thresholds from its
//                             requantizer over the accumulator range of every channel.
// Adds need no pass: both addends already carry the block's shared scale, so an Add of
// the integer graph is an integer add. Each pass checks its preconditions and says which
// node broke them.
#pragma once

#include "export/ir/graph.h"

namespace sq {

void fold_batchnorm(ExportGraph& g);
void requant_to_thresholds(ExportGraph& g);
void infer_datatypes(ExportGraph& g);
void compute_thresholds(ExportGraph& g);

ExportGraph streamline(ExportGraph g);

}  // namespace sq
