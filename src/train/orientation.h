// Orientation soft classification (URSONet): N^3 bins over Z-Y-X Euler angles,
// soft labels from the angular distance to each bin, and Markley decoding.
//   Bins: per axis linspace(0, 1, N) scaled to yaw [-180, 180], pitch [-90, 90],
//   roll [-180, 180] (end points included); bin index = (iy * N + ip) * N + ir.
//   Redundant bins (yaw = 180, or roll = 180, or |pitch| = 90 with yaw != -180) are
//   masked: 204 / 496 / 916 of them for N = 8 / 12 / 16.
//   Soft label: p_i ~ exp(-(2 acos(min(1,|q.h_i|))/pi)^2 / (2 sigma^2)),
//   sigma^2 = (s/N)^2 / 12; masked bins 0; normalized to sum 1.
//   Decode: softmax over the unmasked bins, A = sum_i p_i h_i h_i^T, the eigenvector of
//   A's largest eigenvalue (Eigen::SelfAdjointEigenSolver).
#pragma once

#include <torch/types.h>

#include <Eigen/Geometry>
#include <vector>

namespace sq {

class OrientationBins {
 public:
  explicit OrientationBins(int n, double smooth = 3.0);
  int n() const { return n_; }
  int64_t count() const { return static_cast<int64_t>(n_) * n_ * n_; }
  const torch::Tensor& quaternions() const { return quats_; }  // [K, 4] float64, scalar first
  const torch::Tensor& mask() const { return mask_; }          // [K] bool, true = usable
  int64_t redundant_count() const;
  const torch::Tensor& usable_indices() const { return usable_; }  // [K - redundant] int64

  // q: [B, 4] scalar first (any float dtype, normalized here) -> [B, K] float32 soft
  // labels, computed on the CPU in float64 and returned on q's device.
  torch::Tensor soft_labels(const torch::Tensor& q) const;
  // logits: [B, K] -> [B, 4] float64 CPU unit quaternions (scalar first, w >= 0).
  torch::Tensor decode(const torch::Tensor& logits) const;
  // Markley average of bin quaternions with the given weights [K] (sum 1; masked bins
  // are not dropped here: give them weight 0). w >= 0.
  Eigen::Quaterniond decode_probabilities(const torch::Tensor& probs) const;

 private:
  int n_;
  double sigma2_;
  torch::Tensor quats_, mask_;
  torch::Tensor usable_;          // indices of the unmasked bins
  torch::Tensor hh_, hh_usable_;  // [K, 16] / [K_usable, 16]: h_i h_i^T flattened
};

}  // namespace sq
