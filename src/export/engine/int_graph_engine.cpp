#include "export/engine/int_graph_engine.h"

#include <algorithm>
#include <cmath>

#include "util/error.h"

namespace sq {

namespace {

using Codes = std::vector<int32_t>;

int64_t numel(const std::vector<int64_t>& shape) {
  int64_t n = 1;
  for (int64_t d : shape) n *= d;
  return n;
}

// One output channel of a convolution into `acc` (OH * OW, zeroed by the caller).
template <class Acc>
void conv_channel(const ConvSpec& s, int64_t oc, const int32_t* x, int64_t H, int64_t W, int64_t OH, int64_t OW,
                  Acc* acc) {
  const int64_t k = s.kernel, stride = s.stride, pad = s.pad;
  const int64_t group = oc / (s.out_channels / s.groups);
  const int64_t* w = s.codes.data() + oc * s.weights_per_channel();
  for (int64_t icg = 0; icg < s.in_per_group; ++icg) {
    const int32_t* plane = x + (group * s.in_per_group + icg) * H * W;
    for (int64_t ky = 0; ky < k; ++ky) {
      for (int64_t kx = 0; kx < k; ++kx) {
        const Acc wv = static_cast<Acc>(w[(icg * k + ky) * k + kx]);
        if (wv == 0) continue;
        // Output columns whose input column ox * stride - pad + kx lies inside the image.
        const int64_t ox0 = std::max<int64_t>(0, (pad - kx + stride - 1) / stride);
        const int64_t ox1 = std::min<int64_t>(OW, (W - 1 + pad - kx) / stride + 1);
        for (int64_t oy = 0; oy < OH; ++oy) {
          const int64_t iy = oy * stride - pad + ky;
          if (iy < 0 || iy >= H) continue;
          const int32_t* row = plane + iy * W - pad + kx;
          Acc* a = acc + oy * OW;
          if (stride == 1) {
            for (int64_t ox = ox0; ox < ox1; ++ox) a[ox] += wv * row[ox];
          } else {
            for (int64_t ox = ox0; ox < ox1; ++ox) a[ox] += wv * row[ox * stride];
          }
        }
      }
    }
  }
}

// Conv followed by its MultiThreshold, one channel at a time: the accumulators never
// leave this function.
template <class Acc>
void conv_threshold(const Node& conv, const Node& mt, const Value& in, const Value& acc_value, const Codes& x,
                    Codes& y, ObservedRange* acc_seen) {
  const int64_t H = in.shape[1], W = in.shape[2];
  const int64_t OH = acc_value.shape[1], OW = acc_value.shape[2], plane = OH * OW;
  y.assign(conv.conv.out_channels * plane, 0);
  std::vector<Acc> acc(plane);
  for (int64_t oc = 0; oc < conv.conv.out_channels; ++oc) {
    std::fill(acc.begin(), acc.end(), Acc{0});
    conv_channel<Acc>(conv.conv, oc, x.data(), H, W, OH, OW, acc.data());
    int32_t* out = y.data() + oc * plane;
    for (int64_t i = 0; i < plane; ++i) {
      if (acc_seen) acc_seen->add(acc[i]);
      out[i] = static_cast<int32_t>(mt.mt.thresholds.apply(static_cast<int>(oc), acc[i]));
    }
  }
}

void threshold(const Node& mt, const Value& in, const Codes& x, Codes& y) {
  const int64_t plane = in.shape[1] * in.shape[2];
  y.resize(x.size());
  for (int64_t c = 0; c < in.shape[0]; ++c)
    for (int64_t i = c * plane; i < (c + 1) * plane; ++i)
      y[i] = static_cast<int32_t>(mt.mt.thresholds.apply(static_cast<int>(c), x[i]));
}

}  // namespace

IntGraphEngine::IntGraphEngine(ExportGraph graph) : g_(std::move(graph)) {
  SQ_CHECK(g_.streamlined, "integer engine: the export graph is not streamlined (run export/ir/passes.h streamline)");
  for (const Node& n : g_.nodes) {
    SQ_CHECK(n.op != OpType::BatchNorm, "integer engine: batch norm '" << n.name << "' left in the graph");
    SQ_CHECK(n.op != OpType::Quant || n.inputs.at(0) == g_.input,
             "integer engine: Quant '" << n.name << "' inside the integer graph");
    if (n.op == OpType::Conv) {
      const auto cs = g_.consumers(n.output);
      SQ_CHECK(cs.size() == 1 && cs[0]->op == OpType::MultiThreshold,
               "integer engine: conv '" << n.name << "' must feed exactly one MultiThreshold");
      SQ_CHECK(g_.value(n.output).type.bits <= 62, "integer engine: conv '" << n.name << "' accumulator too wide");
    }
    for (const auto& in : n.inputs)
      SQ_CHECK(in == g_.input || g_.value(in).typed, "integer engine: '" << in << "' has no datatype");
  }
}

std::vector<int32_t> IntGraphEngine::quantize_input(const float* image) const {
  // The input quantizer: the graph's one float step, as quant/integer_engine.cpp.
  const Node& n = *g_.consumers(g_.input).at(0);
  const IntRange r = n.quant.range();
  const int64_t count = numel(g_.value(n.output).shape);
  std::vector<int32_t> y(count);
  for (int64_t j = 0; j < count; ++j) {
    const double q = std::nearbyint(static_cast<double>(image[j]) / n.quant.scale);
    y[j] = static_cast<int32_t>(std::min<double>(std::max<double>(q, r.qmin), r.qmax));
  }
  return y;
}

bool IntGraphEngine::wide_accumulator(const std::string& conv) const { return g_.value(conv).type.bits > 32; }

std::vector<int32_t> IntGraphEngine::run(const float* image, ObservedRanges* observed) const {
  std::map<std::string, Codes> values;
  for (size_t i = 0; i < g_.nodes.size(); ++i) {
    const Node& n = g_.nodes[i];
    const Value& out = g_.value(n.output);
    if (values.count(n.output)) continue;  // a MultiThreshold done with its conv
    if (n.op == OpType::Conv) {  // with its MultiThreshold; no accumulator tensor is kept
      const Node& mt = *g_.consumers(n.output)[0];
      const Value& in = g_.value(n.inputs[0]);
      ObservedRange* seen = observed ? &(*observed)[n.output] : nullptr;
      Codes& t = values[mt.output];
      if (wide_accumulator(n.name))
        conv_threshold<int64_t>(n, mt, in, out, values.at(n.inputs[0]), t, seen);
      else
        conv_threshold<int32_t>(n, mt, in, out, values.at(n.inputs[0]), t, seen);
      if (observed) {
        ObservedRange& r = (*observed)[mt.output];
        for (int32_t v : t) r.add(v);
      }
      continue;
    }
    Codes& y = values[n.output];
    switch (n.op) {
      case OpType::Quant:
        y = quantize_input(image);
        break;
      case OpType::MultiThreshold:
        threshold(n, g_.value(n.inputs[0]), values.at(n.inputs[0]), y);
        break;
      case OpType::Add: {
        const Codes& a = values.at(n.inputs[0]);
        const Codes& b = values.at(n.inputs[1]);
        SQ_CHECK(a.size() == b.size(), "integer engine: Add '" << n.name << "' of different sizes");
        y.resize(a.size());
        for (size_t j = 0; j < a.size(); ++j) y[j] = a[j] + b[j];
        break;
      }
      case OpType::Conv:
      case OpType::BatchNorm:
        SQ_FAIL("integer engine: unexpected " << op_type_name(n.op) << " '" << n.name << "'");
    }
    if (observed) {
      ObservedRange& r = (*observed)[n.output];
      for (int32_t v : y) r.add(v);
    }
  }
  return std::move(values.at(g_.output));
}

}  // namespace sq
