#include "sensitivity/ranking.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <map>
#include <numeric>

namespace sq {

namespace {

double mean_of(const std::vector<double>& v) { return std::accumulate(v.begin(), v.end(), 0.0) / v.size(); }

std::vector<double> ranks(const std::vector<double>& v) {
  std::vector<size_t> order(v.size());
  std::iota(order.begin(), order.end(), 0);
  std::stable_sort(order.begin(), order.end(), [&](size_t a, size_t b) { return v[a] < v[b]; });
  std::vector<double> r(v.size());
  for (size_t i = 0; i < order.size();) {
    size_t j = i;
    while (j + 1 < order.size() && v[order[j + 1]] == v[order[i]]) ++j;
    for (size_t k = i; k <= j; ++k) r[order[k]] = (i + j) / 2.0 + 1;  // ties share the mean rank
    i = j + 1;
  }
  return r;
}

}  // namespace

std::vector<MethodRanking> rank_methods(const std::vector<SweepRow>& rows) {
  std::vector<MethodRanking> out;
  for (SweepMethod m : {SweepMethod::Qat, SweepMethod::Ptq, SweepMethod::Hessian}) {
    MethodRanking mr;
    mr.method = sweep_method_name(m);
    for (const auto& r : rows)
      if (r.method == mr.method && r.is_baseline()) mr.baselines.push_back(r.esa_score);
    if (mr.baselines.size() >= 2) {
      const double mu = mean_of(mr.baselines);
      double s = 0;
      for (double b : mr.baselines) s += (b - mu) * (b - mu);
      mr.spread = std::sqrt(s / (mr.baselines.size() - 1));
    }
    for (const auto& r : rows) {
      if (r.method != mr.method || r.is_baseline()) continue;
      RankedLayer l;
      l.row = &r;
      if (m == SweepMethod::Hessian) {
        const auto it = r.predicted_delta.find(Probe::parse(r.probe).bits);
        l.delta = it == r.predicted_delta.end() ? 0.0 : it->second;
        l.sigma = r.delta_std;
      } else {
        l.delta = mr.baselines.empty() ? r.esa_score : r.esa_score - mean_of(mr.baselines);
        l.sigma = mr.spread * std::sqrt(1.0 + 1.0 / std::max<size_t>(1, mr.baselines.size()));
      }
      mr.layers.push_back(l);
    }
    std::stable_sort(mr.layers.begin(), mr.layers.end(),
                     [](const RankedLayer& a, const RankedLayer& b) { return a.delta > b.delta; });
    if (!mr.layers.empty() || !mr.baselines.empty()) out.push_back(std::move(mr));
  }
  return out;
}

double spearman(const std::vector<double>& a, const std::vector<double>& b) {
  if (a.size() != b.size() || a.size() < 3) return std::numeric_limits<double>::quiet_NaN();
  const auto ra = ranks(a), rb = ranks(b);
  const double ma = mean_of(ra), mb = mean_of(rb);
  double sab = 0, saa = 0, sbb = 0;
  for (size_t i = 0; i < ra.size(); ++i) {
    sab += (ra[i] - ma) * (rb[i] - mb);
    saa += (ra[i] - ma) * (ra[i] - ma);
    sbb += (rb[i] - mb) * (rb[i] - mb);
  }
  if (saa == 0 || sbb == 0) return std::numeric_limits<double>::quiet_NaN();
  return sab / std::sqrt(saa * sbb);
}

std::vector<MethodAgreement> method_agreements(const std::vector<MethodRanking>& rankings) {
  std::vector<MethodAgreement> out;
  for (size_t i = 0; i < rankings.size(); ++i)
    for (size_t j = i + 1; j < rankings.size(); ++j) {
      // probe -> layer -> delta, for each side
      std::map<std::string, std::map<int, double>> a, b;
      for (const auto& l : rankings[i].layers) a[l.row->probe][l.row->layer] = l.delta;
      for (const auto& l : rankings[j].layers) b[l.row->probe][l.row->layer] = l.delta;
      for (const auto& [probe, la] : a) {
        if (!b.count(probe)) continue;
        std::vector<double> xa, xb;
        for (const auto& [layer, d] : la)
          if (b[probe].count(layer)) {
            xa.push_back(d);
            xb.push_back(b[probe][layer]);
          }
        if (xa.size() < 3) continue;
        out.push_back({rankings[i].method, rankings[j].method, probe, static_cast<int>(xa.size()), spearman(xa, xb)});
      }
    }
  return out;
}

}  // namespace sq
