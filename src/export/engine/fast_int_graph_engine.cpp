#include "export/engine/fast_int_graph_engine.h"

#include <ATen/Parallel.h>
#include <torch/torch.h>

#include <algorithm>
#include <cmath>

#include "util/error.h"
#include "quant/requantizer.h"

namespace sq {

namespace {

// float32 holds every integer of [-2^24, 2^24] exactly.
constexpr int64_t kFloat32Exact = int64_t{1} << 24;
constexpr auto kChannelsLast = at::MemoryFormat::ChannelsLast;

bool fits_float32(const IntType& t) { return t.min() - 1 >= -kFloat32Exact && t.max() + 1 <= kFloat32Exact; }

// A layer's requantizer runs in one of quant/requantizer.h's two forms (MultiplyAdd:
// m = a / s, n = b / s, no division; Divide: the requantizer's own operations). Either
// is a monotone function of acc, which is all the verification below needs.

// FINN's MultiThreshold by a binary search in each channel's sorted row:
//   out[c] = offset + #{k : acc >= t_ck} (increasing) or #{k : acc <= t_ck} (decreasing).
template <class T>
void search_thresholds(const T* acc, float* out, int64_t channels, const T* t, int64_t levels,
                       const uint8_t* increasing, float offset) {
  for (int64_t c = 0; c < channels; ++c) {
    const T* row = t + c * levels;
    const int64_t n = increasing[c] ? std::upper_bound(row, row + levels, acc[c]) - row
                                    : (row + levels) - std::lower_bound(row, row + levels, acc[c]);
    out[c] = offset + static_cast<float>(n);
  }
}

// Whether the requantizer in form Divide (mul, add, s) equals the thresholds' count on every
// accumulator of [lo, hi]. Both are monotone step functions of acc (each IEEE operation
// rounding to nearest is monotone), so they agree everywhere when they agree on both
// sides of every threshold that lies in the range, and at the ends for those outside.
// Increasing: level k + 1 is reached iff acc >= t_k. Decreasing: level L - k iff acc <= t_k.
template <bool Divide>
bool requantizer_matches(const MultiThreshold& m, int c, double mul, double add, double s, IntRange out,
                         const AccRange& range) {
  const auto& t = m.thresholds[c];
  const int64_t L = static_cast<int64_t>(t.size());
  const bool inc = m.increasing[c];
  auto level_at = [&](int64_t acc) {
    const double v = static_cast<double>(acc);
    float code = 0;
    requantize_channels_last(&v, &code, 1, 1, &mul, &add, s, static_cast<double>(out.qmin),
                             static_cast<double>(out.qmax), Divide);
    return static_cast<int64_t>(code) - m.out_offset;
  };
  for (int64_t k = 0; k < L; ++k) {
    const int64_t level = inc ? k + 1 : L - k;
    const int64_t fires = inc ? std::max(t[k], range.lo) : std::min(t[k], range.hi);  // first acc that fires
    const int64_t idle = inc ? fires - 1 : fires + 1;                                   // its neighbour
    const bool ever = inc ? t[k] <= range.hi : t[k] >= range.lo;
    if (ever ? level_at(fires) < level : level_at(inc ? range.hi : range.lo) >= level) return false;
    if (ever && idle >= range.lo && idle <= range.hi && level_at(idle) >= level) return false;
  }
  return true;
}

}  // namespace

FastIntGraphEngine::FastIntGraphEngine(const ExportGraph& g, bool force_float64) : input_(g.input), output_(g.output) {
  SQ_CHECK(g.streamlined, "fast integer engine: the export graph is not streamlined");
  input_shape_ = g.value(g.input).shape;
  std::map<std::string, size_t> last_reader;
  for (const Node& n : g.nodes) {
    Step s;
    s.op = n.op;
    s.name = n.name;
    s.output = n.output;
    s.inputs = n.inputs;
    switch (n.op) {
      case OpType::Quant: {
        SQ_CHECK(n.inputs.at(0) == g.input, "fast integer engine: Quant '" << n.name << "' inside the integer graph");
        const IntRange r = n.quant.range();
        s.scale = n.quant.scale;
        s.qmin = static_cast<double>(r.qmin);
        s.qmax = static_cast<double>(r.qmax);
        break;
      }
      case OpType::Conv: {
        const ConvSpec& c = n.conv;
        const IntType& acc = g.value(n.output).type;
        SQ_CHECK(g.value(n.output).typed, "fast integer engine: conv '" << n.name << "' has no accumulator type");
        s.wide = force_float64 || !fits_float32(acc);
        std::vector<double> w(c.codes.begin(), c.codes.end());
        s.weight = torch::tensor(w, torch::kFloat64)
                       .reshape({c.out_channels, c.in_per_group, c.kernel, c.kernel})
                       .to(s.wide ? torch::kFloat64 : torch::kFloat32)
                       .contiguous(kChannelsLast);
        s.stride = c.stride;
        s.pad = c.pad;
        s.groups = c.groups;
        break;
      }
      case OpType::MultiThreshold: {
        const MultiThreshold& m = n.mt.thresholds;
        const Requantizer& r = n.mt.requant;
        Thresholds& t = s.mt;
        const int channels = m.channels();
        t.levels = channels ? static_cast<int64_t>(m.thresholds[0].size()) : 0;
        t.offset = static_cast<double>(m.out_offset);
        const IntType& in = g.value(n.inputs.at(0)).type;
        const Node* conv = g.producer(n.inputs[0]);
        const bool after_conv = conv != nullptr && conv->op == OpType::Conv;
        for (int c = 0; c < channels; ++c) {
          SQ_CHECK(static_cast<int64_t>(m.thresholds[c].size()) == t.levels,
                   "fast integer engine: MultiThreshold '" << n.name << "' has rows of different lengths");
          t.increasing.push_back(m.increasing[c] ? 1 : 0);
          for (int64_t v : m.thresholds[c]) {
            // Thresholds beyond the input's range fire always or never: clamp them to
            // one past it, where float32 stays exact for a float32 accumulator.
            const int64_t clamped = std::min(std::max(v, in.min() - 1), in.max() + 1);
            t.t32.push_back(static_cast<float>(clamped));
            t.t64.push_back(static_cast<double>(clamped));
          }
        }
        // The requantizer replaces the thresholds only where it provably equals them:
        // the multiply-add form if it does on every channel, else the exact form of the
        // requantizer the thresholds came from, else the thresholds are searched.
        const bool has_requant = r.channels() == channels && r.out_scale > 0;
        std::vector<AccRange> ranges;
        for (int c = 0; c < channels && has_requant; ++c)
          ranges.push_back(after_conv ? accumulator_range(conv->conv.channel_codes(c), g.value(conv->inputs[0]).type)
                                      : AccRange{in.min(), in.max()});
        auto all_match = [&](auto divide, const std::vector<double>& mul, const std::vector<double>& add) {
          for (int c = 0; c < channels; ++c)
            if (!requantizer_matches<decltype(divide)::value>(m, c, mul[c], add[c], r.out_scale, r.range, ranges[c]))
              return false;
          return true;
        };
        if (has_requant) {
          std::vector<double> mul(channels), add(channels);
          for (int c = 0; c < channels; ++c) {
            mul[c] = r.a[c] / r.out_scale;
            add[c] = r.b[c] / r.out_scale;
          }
          if (all_match(std::false_type{}, mul, add)) {
            t.form = RequantForm::MultiplyAdd;
            t.mul = std::move(mul);
            t.add = std::move(add);
          } else if (all_match(std::true_type{}, r.a, r.b)) {
            t.form = RequantForm::Divide;
            t.mul = r.a;
            t.add = r.b;
            t.out_scale = r.out_scale;
          }
        }
        t.qmin = static_cast<double>(r.range.qmin);
        t.qmax = static_cast<double>(r.range.qmax);
        break;
      }
      case OpType::Add:
        break;
      case OpType::BatchNorm:
        SQ_FAIL("fast integer engine: batch norm '" << n.name << "' left in the graph");
    }
    for (const auto& in : n.inputs) last_reader[in] = steps_.size();
    steps_.push_back(std::move(s));
  }
  // Which inputs each step may free or overwrite: those no later step reads.
  for (size_t i = 0; i < steps_.size(); ++i)
    for (size_t k = 0; k < steps_[i].inputs.size(); ++k)
      if (last_reader[steps_[i].inputs[k]] == i && steps_[i].inputs[k] != output_) steps_[i].last_use.push_back(k);
}

bool FastIntGraphEngine::float64_conv(const std::string& name) const {
  for (const Step& s : steps_)
    if (s.name == name && s.op == OpType::Conv) return s.wide;
  SQ_FAIL("fast integer engine: no conv '" << name << "'");
}

std::string FastIntGraphEngine::threshold_form(const std::string& name) const {
  for (const Step& s : steps_)
    if (s.name == name && s.op == OpType::MultiThreshold)
      return s.mt.form == RequantForm::MultiplyAdd ? "multiply-add" : s.mt.form == RequantForm::Divide ? "divide" : "search";
  SQ_FAIL("fast integer engine: no MultiThreshold '" << name << "'");
}

void FastIntGraphEngine::requantize(const Thresholds& mt, torch::Tensor& acc) const {
  // acc [B, C, h, w] channels-last, float32 or float64; the result is float32
  // channels-last, in place when acc is float32.
  acc = acc.contiguous(kChannelsLast);
  const bool wide = acc.scalar_type() == torch::kFloat64;
  torch::Tensor out = wide ? torch::empty_like(acc, acc.options().dtype(torch::kFloat32)) : acc;
  const int64_t channels = acc.size(1), pixels = acc.numel() / channels;
  SQ_CHECK(static_cast<int64_t>(mt.increasing.size()) == channels,
           "fast integer engine: " << mt.increasing.size() << " threshold rows for " << channels << " channels");
  float* o = out.data_ptr<float>();
  const int64_t grain = std::max<int64_t>(1, 16384 / channels);
  at::parallel_for(0, pixels, grain, [&](int64_t begin, int64_t end) {
    auto run = [&](const auto* src, const auto* t) {
      const int64_t first = begin * channels;
      if (mt.form != RequantForm::Search) {
        const bool divide = mt.form == RequantForm::Divide;
        requantize_channels_last(src + first, o + first, end - begin, channels, mt.mul.data(), mt.add.data(),
                                 divide ? mt.out_scale : 1.0, mt.qmin, mt.qmax, divide);
        return;
      }
      for (int64_t p = begin; p < end; ++p)
        search_thresholds(src + p * channels, o + p * channels, channels, t, mt.levels, mt.increasing.data(),
                          static_cast<float>(mt.offset));
    };
    if (wide)
      run(acc.data_ptr<double>(), mt.t64.data());
    else
      run(acc.data_ptr<float>(), mt.t32.data());
  });
  acc = out;
}

std::vector<FastIntGraphEngine::StepInfo> FastIntGraphEngine::steps() const {
  std::vector<StepInfo> out;
  for (const Step& s : steps_) out.push_back({s.op, s.name, s.output, s.inputs});
  return out;
}

torch::Tensor FastIntGraphEngine::run_step(size_t i, const std::vector<torch::Tensor>& in, bool overwrite_input) const {
  SQ_CHECK(i < steps_.size(), "fast integer engine: step " << i << " of " << steps_.size());
  const Step& s = steps_[i];
  SQ_CHECK(in.size() == s.inputs.size(), "fast integer engine: step '" << s.name << "' takes " << s.inputs.size()
                                                                       << " inputs, given " << in.size());
  torch::NoGradGuard no_grad;
  switch (s.op) {
    case OpType::Quant:  // in float64, as the reference engine: round half to even
      return torch::clamp(torch::round(in[0].to(torch::kFloat64) / s.scale), s.qmin, s.qmax)
          .to(torch::kFloat32)
          .contiguous(kChannelsLast);
    case OpType::Conv:
      return torch::conv2d(s.wide ? in[0].to(torch::kFloat64) : in[0], s.weight, {}, s.stride, s.pad, 1, s.groups);
    case OpType::MultiThreshold: {
      torch::Tensor y = overwrite_input ? in[0] : in[0].clone(kChannelsLast);
      requantize(s.mt, y);
      return y;
    }
    case OpType::Add:
      return in[0] + in[1];
    case OpType::BatchNorm:
      break;
  }
  SQ_FAIL("fast integer engine: unexpected batch norm '" << s.name << "'");
}

torch::Tensor FastIntGraphEngine::run(const torch::Tensor& images, CodeTrace* trace) const {
  SQ_CHECK(images.dim() == 4 && images.size(1) == input_shape_[0] && images.size(2) == input_shape_[1] &&
               images.size(3) == input_shape_[2],
           "fast integer engine: images " << images.sizes() << " do not match the graph input [B, "
                                          << input_shape_[0] << ", " << input_shape_[1] << ", " << input_shape_[2]
                                          << "]");
  torch::NoGradGuard no_grad;
  // Channels-last throughout: oneDNN convolves NHWC tensors without reordering them,
  // and the requantizer then runs along each pixel's channels.
  std::map<std::string, torch::Tensor> values;
  values[input_] = images.to(torch::kCPU, torch::kFloat32).contiguous(kChannelsLast);
  for (size_t i = 0; i < steps_.size(); ++i) {
    const Step& s = steps_[i];
    std::vector<torch::Tensor> in;
    for (const auto& name : s.inputs) in.push_back(values.at(name));
    // A MultiThreshold whose only input no later step reads requantizes it in place.
    const bool owned = s.op == OpType::MultiThreshold && !s.last_use.empty();
    for (size_t k : s.last_use) values.erase(s.inputs[k]);
    torch::Tensor y = run_step(i, in, owned);
    in.clear();
    if (trace && s.op != OpType::Conv) trace->push_back({s.output, y.clone()});  // later steps may work in place
    values[s.output] = std::move(y);
  }
  return values.at(output_).contiguous();
}

}  // namespace sq
