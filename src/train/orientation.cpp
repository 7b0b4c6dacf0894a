#include "train/orientation.h"

#include <torch/torch.h>

#include <Eigen/Eigenvalues>
#include <cmath>
#include <limits>

#include "data/pose.h"
#include "util/error.h"

namespace sq {
namespace {

constexpr double kPi = 3.14159265358979323846;

// linspace(0, 1, n) scaled to [lo, hi], end points exact.
double axis_value(int i, int n, double lo, double hi) {
  return lo + (hi - lo) * static_cast<double>(i) / static_cast<double>(n - 1);
}

// Largest-eigenvalue eigenvector of the symmetric 4x4 matrix A (row-major, 16 doubles),
// as a unit quaternion with w >= 0.
Eigen::Quaterniond markley_eigenvector(const double* a) {
  const Eigen::Matrix4d A = Eigen::Map<const Eigen::Matrix<double, 4, 4, Eigen::RowMajor>>(a);
  Eigen::SelfAdjointEigenSolver<Eigen::Matrix4d> solver(A);
  SQ_CHECK(solver.info() == Eigen::Success, "orientation decode: eigen decomposition failed");
  Eigen::Vector4d v = solver.eigenvectors().col(3);  // eigenvalues are sorted ascending
  if (v(0) < 0) v = -v;
  v.normalize();
  return Eigen::Quaterniond(v(0), v(1), v(2), v(3));
}

}  // namespace

// Redundant bins. The rule is applied to grid indices (iy, ip, ir), never to float
// comparisons of angles:
//   yaw = +180 (iy = N-1)             duplicates yaw = -180;
//   roll = +180 (ir = N-1)            duplicates roll = -180;
//   |pitch| = 90 (ip = 0 or N-1) with yaw != -180 (iy != 0): at gimbal lock only the
//   difference (or sum) of yaw and roll matters, so the yaw = -180 row with all roll
//   values already covers that circle.
// Counted as a union: 2N^2 - N (yaw or roll end) + 2(N-2)(N-1) (gimbal lock, not yet
// counted) = 204 / 496 / 916 for N = 8 / 12 / 16, the counts the paper's bin layout gives.
OrientationBins::OrientationBins(int n, double smooth) : n_(n) {
  SQ_CHECK(n >= 2, "orientation bins: the number of bins per axis (ori_bins) must be >= 2, got " << n);
  SQ_CHECK(smooth > 0 && std::isfinite(smooth),
           "orientation bins: the smoothing factor (ori_smooth) must be > 0, got " << smooth);
  const double s_over_n = smooth / n;
  sigma2_ = s_over_n * s_over_n / 12.0;

  const int64_t k = count();
  quats_ = torch::empty({k, 4}, torch::kFloat64);
  mask_ = torch::empty({k}, torch::kBool);
  auto q = quats_.accessor<double, 2>();
  auto m = mask_.accessor<bool, 1>();
  const double deg = kPi / 180.0;
  for (int iy = 0; iy < n; ++iy) {
    for (int ip = 0; ip < n; ++ip) {
      for (int ir = 0; ir < n; ++ir) {
        const int64_t i = (static_cast<int64_t>(iy) * n + ip) * n + ir;
        const Eigen::Quaterniond h = quat_from_euler_zyx(axis_value(iy, n, -180, 180) * deg,
                                                         axis_value(ip, n, -90, 90) * deg,
                                                         axis_value(ir, n, -180, 180) * deg);
        q[i][0] = h.w();
        q[i][1] = h.x();
        q[i][2] = h.y();
        q[i][3] = h.z();
        const bool yaw_end = iy == n - 1, roll_end = ir == n - 1;
        const bool gimbal = (ip == 0 || ip == n - 1) && iy != 0;
        m[i] = !(yaw_end || roll_end || gimbal);
      }
    }
  }
  usable_ = mask_.nonzero().squeeze(1);
  // Outer products h_i h_i^T flattened to 16 values: A = p . hh is one matrix product.
  hh_ = (quats_.unsqueeze(2) * quats_.unsqueeze(1)).reshape({k, 16}).contiguous();
  hh_usable_ = hh_.index_select(0, usable_).contiguous();
}

int64_t OrientationBins::redundant_count() const { return count() - usable_.size(0); }

torch::Tensor OrientationBins::soft_labels(const torch::Tensor& q) const {
  SQ_CHECK(q.dim() == 2 && q.size(1) == 4,
           "soft_labels: expected quaternions of shape [B, 4] (scalar first), got " << q.sizes());
  torch::NoGradGuard no_grad;
  torch::Tensor qd = q.detach().to(torch::kCPU, torch::kFloat64);
  const torch::Tensor norm = qd.norm(2, 1, /*keepdim=*/true);
  SQ_CHECK(norm.min().item<double>() > 0, "soft_labels: a quaternion has zero norm");
  qd = qd / norm;
  // d_i = 2 acos(min(1, |q.h_i|)) / pi in [0, 1]; p_i ~ exp(-d_i^2 / (2 sigma^2)).
  // Computed as a masked softmax of the exponent, so nothing underflows before normalizing.
  const torch::Tensor d = qd.mm(quats_.t()).abs_().clamp_max_(1.0).acos_().mul_(2.0 / kPi);
  torch::Tensor e = d.square().mul_(-1.0 / (2.0 * sigma2_));
  e.masked_fill_(mask_.logical_not().unsqueeze(0), -std::numeric_limits<double>::infinity());
  return e.softmax(1).to(q.device(), torch::kFloat32);
}

torch::Tensor OrientationBins::decode(const torch::Tensor& logits) const {
  SQ_CHECK(logits.dim() == 2 && logits.size(1) == count(),
           "orientation decode: expected logits of shape [B, " << count() << "] (N = " << n_
                                                              << "), got " << logits.sizes());
  torch::NoGradGuard no_grad;
  // Softmax over the usable bins only: masked bins get probability 0 (logit -inf).
  const torch::Tensor p =
      logits.detach().to(torch::kCPU, torch::kFloat64).index_select(1, usable_).softmax(1);
  const torch::Tensor a = p.mm(hh_usable_).contiguous();  // [B, 16] = sum_i p_i h_i h_i^T
  const int64_t b = a.size(0);
  torch::Tensor out = torch::empty({b, 4}, torch::kFloat64);
  const double* ap = a.data_ptr<double>();
  double* op = out.data_ptr<double>();
  for (int64_t i = 0; i < b; ++i) {
    const Eigen::Quaterniond r = markley_eigenvector(ap + 16 * i);
    op[4 * i + 0] = r.w();
    op[4 * i + 1] = r.x();
    op[4 * i + 2] = r.y();
    op[4 * i + 3] = r.z();
  }
  return out;
}

Eigen::Quaterniond OrientationBins::decode_probabilities(const torch::Tensor& probs) const {
  SQ_CHECK(probs.numel() == count(), "orientation decode: expected " << count()
                                         << " bin probabilities (N = " << n_ << "), got "
                                         << probs.numel());
  torch::NoGradGuard no_grad;
  const torch::Tensor p = probs.detach().to(torch::kCPU, torch::kFloat64).reshape({1, count()});
  const torch::Tensor a = p.mm(hh_).contiguous();
  return markley_eigenvector(a.data_ptr<double>());
}

}  // namespace sq
