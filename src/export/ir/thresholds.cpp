#include "export/ir/thresholds.h"

#include <algorithm>

#include "util/error.h"

namespace sq {

int64_t MultiThreshold::apply(int c, int64_t acc) const {
  const auto& t = thresholds.at(c);
  // Sorted rows: a binary search counts the thresholds that fire.
  const int64_t n = increasing[c] ? std::upper_bound(t.begin(), t.end(), acc) - t.begin()
                                  : t.end() - std::lower_bound(t.begin(), t.end(), acc);
  return out_offset + n;
}

MultiThreshold fold_thresholds(const Requantizer& r, const AccRange& acc) {
  return fold_thresholds(r, std::vector<AccRange>(r.a.size(), acc));
}

MultiThreshold fold_thresholds(const Requantizer& r, const std::vector<AccRange>& ranges) {
  const int channels = static_cast<int>(r.a.size());
  SQ_CHECK(static_cast<int>(ranges.size()) == channels,
           "thresholds: " << ranges.size() << " accumulator ranges for " << channels << " channels");
  const int64_t levels = r.range.qmax - r.range.qmin;
  MultiThreshold m;
  m.out_offset = r.range.qmin;
  m.increasing.resize(channels);
  m.thresholds.assign(channels, std::vector<int64_t>(levels));
  for (int c = 0; c < channels; ++c) {
    const AccRange& acc = ranges[c];
    SQ_CHECK(acc.lo <= acc.hi, "thresholds: empty accumulator range of channel " << c);
    auto f = [&](int64_t a) { return r.apply_one(c, static_cast<double>(a)); };
    const bool inc = f(acc.hi) >= f(acc.lo);
    m.increasing[c] = inc;
    for (int64_t k = 1; k <= levels; ++k) {
      const int64_t target = r.range.qmin + k;
      // Increasing: the least acc with f(acc) >= target. Decreasing: the largest.
      int64_t lo = acc.lo, hi = acc.hi;
      int64_t t;
      if (inc) {
        if (f(hi) < target) {
          t = acc.hi + 1;  // never fires
        } else {
          while (lo < hi) {
            const int64_t mid = lo + (hi - lo) / 2;
            if (f(mid) >= target) hi = mid; else lo = mid + 1;
          }
          t = lo;
        }
      } else {
        if (f(lo) < target) {
          t = acc.lo - 1;  // never fires
        } else {
          while (lo < hi) {
            const int64_t mid = lo + (hi - lo + 1) / 2;
            if (f(mid) >= target) lo = mid; else hi = mid - 1;
          }
          t = lo;
        }
      }
      m.thresholds[c][k - 1] = t;
    }
    std::sort(m.thresholds[c].begin(), m.thresholds[c].end());
  }
  return m;
}

int threshold_bits(const MultiThreshold& mt) {
  int bits = 2;
  for (const auto& channel : mt.thresholds)
    for (int64_t t : channel) {
      const uint64_t magnitude = static_cast<uint64_t>(t < 0 ? ~t : t);  // two's complement: -1 -> 0
      int b = 1;
      while (b < 64 && (magnitude >> (b - 1)) != 0) ++b;
      bits = std::max(bits, b);
    }
  return bits;
}

}  // namespace sq
