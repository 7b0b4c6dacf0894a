#include "sensitivity/ranking.h"

#include <algorithm>
#include <cmath>
#include <numeric>
#include <set>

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

// The rows that are one measurement repeated: same method, layer, probe and base.
std::string repeat_group(const SweepRow& r) {
  return r.method + "|" + std::to_string(r.layer) + "|" + r.probe + "|" + r.base;
}

double predicted_at_probe(const SweepRow& r) {
  const auto it = r.predicted_delta.find(Probe::parse(r.probe).bits);
  return it == r.predicted_delta.end() ? 0.0 : it->second;
}

// Paired values of two layer -> delta maps over their common layers.
void common(const std::map<int, double>& a, const std::map<int, double>& b, std::vector<double>* xa,
            std::vector<double>* xb) {
  for (const auto& [layer, d] : a)
    if (const auto it = b.find(layer); it != b.end()) {
      xa->push_back(d);
      xb->push_back(it->second);
    }
}

double median(std::vector<double> v) {
  if (v.empty()) return kNaN;
  std::sort(v.begin(), v.end());
  const size_t n = v.size();
  return n % 2 ? v[n / 2] : 0.5 * (v[n / 2 - 1] + v[n / 2]);
}

}  // namespace

std::vector<SweepRow> mean_over_repeats(const std::vector<SweepRow>& rows) {
  std::vector<SweepRow> out;
  std::map<std::string, size_t> at;
  std::map<std::string, double> se2;  // summed squared standard errors of the predictions
  for (const auto& r : rows) {
    if (r.is_baseline()) {
      out.push_back(r);
      continue;
    }
    const std::string key = repeat_group(r);
    const auto [it, fresh] = at.emplace(key, out.size());
    se2[key] += r.delta_std * r.delta_std;
    if (fresh) {
      out.push_back(r);
      out.back().merged_repeats = 1;
      continue;
    }
    SweepRow& m = out[it->second];
    const double n = m.merged_repeats;
    const auto mean_in = [n](double& acc, double v) { acc = (acc * n + v) / (n + 1); };
    mean_in(m.esa_score, r.esa_score);
    mean_in(m.e_q_deg, r.e_q_deg);
    mean_in(m.e_t_m, r.e_t_m);
    mean_in(m.val_loss, r.val_loss);
    for (auto& [bits, v] : m.predicted_delta)
      if (const auto p = r.predicted_delta.find(bits); p != r.predicted_delta.end()) mean_in(v, p->second);
    m.seconds += r.seconds;
    m.merged_repeats += 1;
    m.delta_std = std::sqrt(se2[key]) / m.merged_repeats;
  }
  return out;
}

std::vector<MethodRanking> rank_methods(const std::vector<SweepRow>& rows) {
  std::vector<MethodRanking> out;
  const std::vector<SweepRow> merged = mean_over_repeats(rows);
  for (SweepMethod m : all_sweep_methods()) {
    MethodRanking mr;
    mr.method = sweep_method_name(m);
    const bool predicts = predicts_loss(m);
    for (const auto& r : rows)
      if (r.method == mr.method && r.is_baseline()) mr.baselines.push_back(r.esa_score);
    if (mr.baselines.size() >= 2) {
      const double mu = mean_of(mr.baselines);
      double s = 0;
      for (double b : mr.baselines) s += (b - mu) * (b - mu);
      mr.spread = std::sqrt(s / (mr.baselines.size() - 1));
    }
    const double base = mr.baselines.empty() ? 0.0 : mean_of(mr.baselines);
    const auto delta_of = [&](const SweepRow& r) { return predicts ? predicted_at_probe(r) : r.esa_score - base; };
    std::map<std::string, std::map<int, double>> repeats;  // repeat group -> repeat -> delta
    for (const auto& r : rows)
      if (r.method == mr.method && !r.is_baseline()) repeats[repeat_group(r)][r.repeat] = delta_of(r);
    for (const auto& r : merged) {
      if (r.method != mr.method || r.is_baseline()) continue;
      RankedLayer l;
      l.row = r;
      l.delta = delta_of(r);
      l.sigma = predicts ? r.delta_std
                         : mr.spread * std::sqrt(1.0 / r.merged_repeats + 1.0 / std::max<size_t>(1, mr.baselines.size()));
      l.by_repeat = repeats[repeat_group(r)];
      mr.layers.push_back(l);
    }
    std::stable_sort(mr.layers.begin(), mr.layers.end(),
                     [](const RankedLayer& a, const RankedLayer& b) { return a.delta > b.delta; });
    if (!mr.layers.empty() || !mr.baselines.empty()) out.push_back(std::move(mr));
  }
  return out;
}

double spearman(const std::vector<double>& a, const std::vector<double>& b) {
  if (a.size() != b.size() || a.size() < 3) return kNaN;
  const auto ra = ranks(a), rb = ranks(b);
  const double ma = mean_of(ra), mb = mean_of(rb);
  double sab = 0, saa = 0, sbb = 0;
  for (size_t i = 0; i < ra.size(); ++i) {
    sab += (ra[i] - ma) * (rb[i] - mb);
    saa += (ra[i] - ma) * (ra[i] - ma);
    sbb += (rb[i] - mb) * (rb[i] - mb);
  }
  if (saa == 0 || sbb == 0) return kNaN;
  return sab / std::sqrt(saa * sbb);
}

double spearman_top_k(const std::vector<double>& a, const std::vector<double>& b, int k) {
  if (a.size() != b.size()) return kNaN;
  std::set<size_t> keep;
  for (const auto* v : {&a, &b}) {
    std::vector<size_t> order(v->size());
    std::iota(order.begin(), order.end(), 0);
    std::stable_sort(order.begin(), order.end(), [&](size_t i, size_t j) { return (*v)[i] > (*v)[j]; });
    for (size_t i = 0; i < order.size() && static_cast<int>(i) < k; ++i) keep.insert(order[i]);
  }
  std::vector<double> xa, xb;
  for (size_t i : keep) {
    xa.push_back(a[i]);
    xb.push_back(b[i]);
  }
  return spearman(xa, xb);
}

std::vector<Reliability> test_retest(const std::vector<MethodRanking>& rankings, int top_k) {
  std::vector<Reliability> out;
  for (const auto& m : rankings) {
    std::map<std::string, std::map<int, std::map<int, double>>> by_probe;  // probe -> repeat -> layer -> delta
    for (const auto& l : m.layers)
      for (const auto& [repeat, d] : l.by_repeat) by_probe[l.row.probe][repeat][l.row.layer] = d;
    for (const auto& [probe, repeats] : by_probe) {
      bool found = false;
      for (auto a = repeats.begin(); a != repeats.end() && !found; ++a)
        for (auto b = std::next(a); b != repeats.end() && !found; ++b) {
          std::vector<double> xa, xb;
          common(a->second, b->second, &xa, &xb);
          if (xa.size() < 3) continue;
          out.push_back({m.method, probe, a->first, b->first, static_cast<int>(xa.size()), spearman(xa, xb),
                         spearman_top_k(xa, xb, top_k)});
          found = true;
        }
    }
  }
  return out;
}

std::vector<MethodAgreement> method_agreements(const std::vector<MethodRanking>& rankings, int top_k,
                                               const std::vector<Reliability>& reliabilities) {
  const auto reliability = [&](const std::string& method, const std::string& probe) {
    for (const auto& r : reliabilities)
      if (r.method == method && r.probe == probe) return r.rho;
    return kNaN;
  };
  std::vector<MethodAgreement> out;
  for (size_t i = 0; i < rankings.size(); ++i)
    for (size_t j = i + 1; j < rankings.size(); ++j) {
      std::map<std::string, std::map<int, double>> a, b;  // probe -> layer -> delta
      for (const auto& l : rankings[i].layers) a[l.row.probe][l.row.layer] = l.delta;
      for (const auto& l : rankings[j].layers) b[l.row.probe][l.row.layer] = l.delta;
      for (const auto& [probe, la] : a) {
        if (!b.count(probe)) continue;
        std::vector<double> xa, xb;
        common(la, b[probe], &xa, &xb);
        if (xa.size() < 3) continue;
        MethodAgreement g{rankings[i].method, rankings[j].method, probe, static_cast<int>(xa.size()), spearman(xa, xb)};
        g.rho_top = spearman_top_k(xa, xb, top_k);
        const double ra = reliability(g.a, probe), rb = reliability(g.b, probe);
        if (ra >= 0 && rb >= 0) g.ceiling = std::sqrt(ra * rb);
        out.push_back(g);
      }
    }
  return out;
}

std::vector<PerBitCheck> per_bit_checks(const std::vector<SweepRow>& rows) {
  const std::vector<SweepRow> merged = mean_over_repeats(rows);
  std::vector<PerBitCheck> out;
  for (SweepMethod by : {SweepMethod::Ptq, SweepMethod::PtqRaw}) {
    const std::string probe_method = sweep_method_name(by);
    std::vector<double> base_loss;
    for (const auto& r : rows)
      if (r.method == probe_method && r.is_baseline() && r.val_loss > 0) base_loss.push_back(r.val_loss);
    if (base_loss.empty()) continue;
    const double base = mean_of(base_loss);
    std::map<int, std::map<int, double>> measured;  // layer -> bits -> val loss increase
    for (const auto& r : merged) {
      if (r.method != probe_method || r.is_baseline()) continue;
      const Probe p = Probe::parse(r.probe);
      if (p.kind == Probe::Kind::Weight && p.bits < 8) measured[r.layer][p.bits] = r.val_loss - base;
    }
    for (SweepMethod m : all_sweep_methods()) {
      if (!predicts_loss(m)) continue;
      PerBitCheck c;
      c.method = sweep_method_name(m);
      c.measured_by = probe_method;
      std::set<int> seen;
      for (const auto& r : merged) {
        if (r.method != c.method || r.is_baseline() || !seen.insert(r.layer).second) continue;
        const auto it = measured.find(r.layer);
        if (it == measured.end() || it->second.size() < 2) continue;
        ++c.layers;
        for (const auto& [bits, d] : it->second)
          if (const auto p = r.predicted_delta.find(bits); p != r.predicted_delta.end())
            c.points.push_back({r.layer, bits, d, p->second});
      }
      if (c.points.empty()) continue;
      std::vector<double> xm, xp, ratios;
      std::map<int, std::pair<std::vector<double>, std::vector<double>>> at_bits;
      for (const auto& p : c.points) {
        xm.push_back(p.measured);
        xp.push_back(p.predicted);
        at_bits[p.bits].first.push_back(p.measured);
        at_bits[p.bits].second.push_back(p.predicted);
        if (p.measured > 0) ratios.push_back(p.predicted / p.measured);
      }
      c.rho = spearman(xm, xp);
      for (const auto& [bits, v] : at_bits)
        if (v.first.size() >= 3) c.rho_at_bits[bits] = spearman(v.first, v.second);
      c.median_ratio = median(ratios);
      out.push_back(std::move(c));
    }
  }
  return out;
}

}  // namespace sq
