#include "quant/requantizer.h"

#include <algorithm>
#include <cmath>

namespace sq {

int64_t Requantizer::apply_one(int c, double acc) const {
  const double v = std::nearbyint((acc * a.at(c) + b.at(c)) / out_scale);
  return static_cast<int64_t>(std::min<double>(std::max<double>(v, range.qmin), range.qmax));
}

}  // namespace sq
