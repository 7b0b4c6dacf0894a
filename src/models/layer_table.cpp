#include "models/layer_table.h"

#include <algorithm>
#include <cstdio>
#include <nlohmann/json.hpp>
#include <sstream>

#include "util/error.h"

namespace sq {

namespace {

// torchvision's _make_divisible: nearest multiple of `divisor`, at least `divisor`, and
// never more than 10% below v.
int make_divisible(double v, int divisor = 8) {
  int new_v = std::max(divisor, static_cast<int>(v + divisor / 2.0) / divisor * divisor);
  if (new_v < 0.9 * v) new_v += divisor;
  return new_v;
}

// torchvision's inverted residual setting: expansion t, channels c, repeats n, stride s.
struct StageSetting {
  int t, c, n, s;
};
constexpr StageSetting kStages[] = {{1, 16, 1, 1},  {6, 24, 2, 2},  {6, 32, 3, 2}, {6, 64, 4, 2},
                                    {6, 96, 3, 1},  {6, 160, 3, 2}, {6, 320, 1, 1}};
constexpr int kFirstChannels = 32;
constexpr int kLastChannels = 1280;

// Conv output size with padding k/2 (PyTorch's formula).
int conv_out(int in, int k, int s) { return (in + 2 * (k / 2) - k) / s + 1; }

// Appends one conv (+ its batch norm) to `layers`, chaining input size from the last one.
class TableBuilder {
 public:
  TableBuilder(int h, int w) : h_(h), w_(w) {}

  LayerInfo& add(std::string name, std::string bn_name, LayerRole role, int block, int cin,
                 int cout, int k, int stride, int groups) {
    LayerInfo l;
    l.index = static_cast<int>(layers_.size());
    l.name = std::move(name);
    l.bn_name = std::move(bn_name);
    l.role = role;
    l.block = block;
    l.cin = cin;
    l.cout = cout;
    l.k = k;
    l.stride = stride;
    l.groups = groups;
    l.in_h = h_;
    l.in_w = w_;
    l.out_h = conv_out(h_, k, stride);
    l.out_w = conv_out(w_, k, stride);
    const int64_t weights = static_cast<int64_t>(cout) * (cin / groups) * k * k;
    l.params = weights;
    l.bn_params = 2 * static_cast<int64_t>(cout);
    l.macs = weights * l.out_h * l.out_w;
    h_ = l.out_h;
    w_ = l.out_w;
    layers_.push_back(std::move(l));
    return layers_.back();
  }
  std::vector<LayerInfo> take() { return std::move(layers_); }

 private:
  int h_, w_;
  std::vector<LayerInfo> layers_;
};

}  // namespace

const char* layer_role_name(LayerRole r) {
  switch (r) {
    case LayerRole::First: return "first";
    case LayerRole::Expand: return "expand";
    case LayerRole::Depthwise: return "depthwise";
    case LayerRole::Project: return "project";
    case LayerRole::Last: return "last";
  }
  return "?";
}

LayerTable LayerTable::build(const ModelConfig& c) {
  validate_model_config(c, "model config");
  TableBuilder b(c.image_h, c.image_w);
  int cin = make_divisible(kFirstChannels * c.width_mult);
  b.add("features.0.0", "features.0.1", LayerRole::First, 0, 3, cin, 3, 2, 1);

  int block = 1;
  for (const auto& st : kStages) {
    const int cout = make_divisible(st.c * c.width_mult);
    for (int i = 0; i < st.n; ++i, ++block) {
      const int stride = i == 0 ? st.s : 1;
      const int hidden = cin * st.t;
      const std::string p = "features." + std::to_string(block) + ".conv.";
      // Children of the block's `conv` Sequential: [expand ConvBNReLU], depthwise
      // ConvBNReLU, project conv, its batch norm.
      int child = 0;
      if (st.t != 1) {
        const std::string e = p + std::to_string(child++);
        b.add(e + ".0", e + ".1", LayerRole::Expand, block, cin, hidden, 1, 1, 1);
      }
      const std::string d = p + std::to_string(child++);
      b.add(d + ".0", d + ".1", LayerRole::Depthwise, block, hidden, hidden, 3, stride, hidden);
      const std::string proj = p + std::to_string(child);
      const std::string proj_bn = p + std::to_string(child + 1);
      LayerInfo& pl = b.add(proj, proj_bn, LayerRole::Project, block, hidden, cout, 1, 1, 1);
      pl.residual_out = stride == 1 && cin == cout;
      cin = cout;
    }
  }
  const int last = make_divisible(kLastChannels * std::max(1.0, c.width_mult));
  b.add("features." + std::to_string(block) + ".0", "features." + std::to_string(block) + ".1",
        LayerRole::Last, block, cin, last, 1, 1, 1);

  LayerTable t;
  t.layers_ = b.take();
  return t;
}

const LayerInfo& LayerTable::at(int index) const {
  SQ_CHECK(index >= 0 && index < static_cast<int>(layers_.size()),
           "layer index " << index << " is out of range 0.." << layers_.size() - 1);
  return layers_[index];
}

const LayerInfo& LayerTable::find(const std::string& key) const {
  for (const auto& l : layers_)
    if (l.name == key) return l;
  const bool digits = !key.empty() && key.size() <= 4 &&
                      std::all_of(key.begin(), key.end(), [](char ch) { return ch >= '0' && ch <= '9'; });
  if (digits) {
    const int i = std::stoi(key);
    if (i < static_cast<int>(layers_.size())) return layers_[i];
  }
  SQ_FAIL("unknown layer '" << key << "': expected a convolution's state-dict name ('"
                            << layers_.front().name << "', '" << layers_[1].name << "', ..., '"
                            << layers_.back().name << "'; see 'spacequant info') or an index 0.."
                            << layers_.size() - 1);
}

int64_t LayerTable::total_params() const {
  int64_t n = 0;
  for (const auto& l : layers_) n += l.params + l.bn_params;
  return n;
}

int64_t LayerTable::total_macs() const {
  int64_t n = 0;
  for (const auto& l : layers_) n += l.macs;
  return n;
}

int LayerTable::feature_channels() const { return layers_.back().cout; }

nlohmann::json LayerTable::to_json(const BitsFn& bits) const {
  nlohmann::json rows = nlohmann::json::array();
  for (const auto& l : layers_) {
    const auto [wb, ab] = bits(l);
    rows.push_back({{"index", l.index},   {"name", l.name},       {"role", layer_role_name(l.role)},
                    {"cin", l.cin},       {"cout", l.cout},       {"k", l.k},
                    {"stride", l.stride}, {"groups", l.groups},   {"out_h", l.out_h},
                    {"out_w", l.out_w},   {"params", l.params},   {"macs", l.macs},
                    {"weight_bits", wb},  {"act_bits", ab}});
  }
  return {{"layers", rows}, {"total_params", total_params()}, {"total_macs", total_macs()}};
}

std::string LayerTable::to_text(const BitsFn& bits) const {
  std::ostringstream os;
  char line[256];
  const char* fmt = "%5s  %-22s %-9s %5s %5s %2s %2s %6s %9s %10s %13s %3s %3s %s\n";
  std::snprintf(line, sizeof line, fmt, "index", "name", "role", "cin", "cout", "k", "s", "groups",
                "out HxW", "params", "MACs", "W", "A", "");
  os << line;
  auto bits_text = [](int b) { return b >= 32 ? std::string("f32") : std::to_string(b); };
  for (const auto& l : layers_) {
    const auto [wb, ab] = bits(l);
    const std::string out = std::to_string(l.out_h) + "x" + std::to_string(l.out_w);
    std::snprintf(line, sizeof line, fmt, std::to_string(l.index).c_str(), l.name.c_str(),
                  layer_role_name(l.role), std::to_string(l.cin).c_str(),
                  std::to_string(l.cout).c_str(), std::to_string(l.k).c_str(),
                  std::to_string(l.stride).c_str(), std::to_string(l.groups).c_str(), out.c_str(),
                  std::to_string(l.params).c_str(), std::to_string(l.macs).c_str(),
                  bits_text(wb).c_str(), bits_text(ab).c_str(),
                  l.residual_out ? "+ block input" : "");
    os << line;
  }
  os << "W/A: weight/activation bits (f32 = Float32); '+ block input': residual add after this conv\n"
     << "total: " << layers_.size() << " convolutions, " << total_params() << " parameters, "
     << total_macs() << " MACs\n";
  return os.str();
}

}  // namespace sq
