// Each method's ranking of the layers and how far two methods agree: Spearman's rank
// correlation over the layers both measured with the same probe.
#pragma once

#include <string>
#include <vector>

#include "sensitivity/results.h"

namespace sq {

struct RankedLayer {
  const SweepRow* row = nullptr;
  double delta = 0;  // qat, ptq: run ESA - mean baseline ESA; hessian: predicted increase at the probe
  double sigma = 0;  // its uncertainty (baseline spread x sqrt(1 + 1/R); Hutchinson's standard error)
};

struct MethodRanking {
  std::string method;
  std::vector<double> baselines;  // qat, ptq: the baseline ESA of each repeat
  double spread = 0;              // their sample standard deviation
  std::vector<RankedLayer> layers;  // most sensitive first
};

// One ranking per method present in `rows`, in the order qat, ptq, hessian.
std::vector<MethodRanking> rank_methods(const std::vector<SweepRow>& rows);

// Spearman's rho of two equally long samples (average ranks for ties); NaN under 3 values
// or when one sample is constant.
double spearman(const std::vector<double>& a, const std::vector<double>& b);

struct MethodAgreement {
  std::string a, b, probe;
  int layers = 0;
  double rho = 0;
};
// Every pair of methods with at least 3 layers measured by both at the same probe.
std::vector<MethodAgreement> method_agreements(const std::vector<MethodRanking>& rankings);

}  // namespace sq
