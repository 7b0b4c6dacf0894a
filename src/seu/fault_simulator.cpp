#include "seu/fault_simulator.h"

#include <torch/torch.h>

#include <algorithm>
#include <limits>

#include "export/dataflow/units.h"
#include "seu/secded.h"
#include "util/error.h"

namespace sq {

struct FaultSimulator::Unit {
  std::string name, in_value, out_value;  // name: the unit's (its conv's, or the MultiThreshold's)
  const ConvSpec* conv = nullptr;         // weights [OC, IC/g, k, k]; nullptr for a Thresholding unit
  int acc_bits = 0;                       // the HLS accumulator's signed width
  // Whether every sum of products of W-bit weights (upset ones included) and the input
  // codes is exact in float32 (|sum| <= 2^24), else the upset channels run in float64.
  bool float32_exact = false;
  const MultiThreshold* mt = nullptr;
  IntType out_type;
  int weight_space = -1, threshold_space = -1;
  size_t conv_step = 0, mt_step = 0;
};

// Element changes: [space][copy] -> element -> code.
struct FaultSimulator::Changes {
  std::map<std::pair<size_t, int>, std::map<int64_t, int64_t>> by_space;
  const std::map<int64_t, int64_t>* find(int space, int copy) const {
    if (space < 0) return nullptr;
    const auto it = by_space.find({static_cast<size_t>(space), copy});
    return it == by_space.end() ? nullptr : &it->second;
  }
};

namespace {

// An element's code under `changes` (nullptr: none).
int64_t changed_or(const std::map<int64_t, int64_t>* changes, int64_t element, int64_t code) {
  if (!changes) return code;
  const auto it = changes->find(element);
  return it == changes->end() ? code : it->second;
}

torch::Tensor index_tensor(const std::vector<int64_t>& v) {
  return torch::tensor(v, torch::kInt64);
}

// Images of `rows` [n, ...] that differ from `gold` [n, ...].
std::vector<int64_t> differing_rows(const torch::Tensor& rows, const torch::Tensor& gold) {
  const torch::Tensor ne = rows.ne(gold).reshape({rows.size(0), -1}).any(1).contiguous();
  std::vector<int64_t> out;
  const bool* p = ne.data_ptr<bool>();
  for (int64_t i = 0; i < ne.size(0); ++i)
    if (p[i]) out.push_back(i);
  return out;
}

// Bitwise majority of three copies' codes of `type` (two's complement in its bits).
torch::Tensor vote(const torch::Tensor& a, const torch::Tensor& b, const torch::Tensor& c, const IntType& type) {
  const int bits = type.bipolar ? 1 : type.bits;
  const int64_t mask = (int64_t{1} << bits) - 1;
  auto raw = [&](const torch::Tensor& x) {
    torch::Tensor v = x.to(torch::kInt64);
    if (type.bipolar) v = v.gt(0).to(torch::kInt64);
    return v.bitwise_and(mask);
  };
  const torch::Tensor ra = raw(a), rb = raw(b), rc = raw(c);
  torch::Tensor m = ra.bitwise_and(rb).bitwise_or(ra.bitwise_and(rc)).bitwise_or(rb.bitwise_and(rc));
  if (type.bipolar)
    m = m * 2 - 1;
  else if (type.is_signed)
    m = torch::where(m.ge(int64_t{1} << (bits - 1)), m - (int64_t{1} << bits), m);
  return m.to(torch::kFloat32);
}

}  // namespace

FaultSimulator::FaultSimulator(const ExportGraph& g, const DesignMemories& mem, const torch::Tensor& images)
    : graph_(g), mem_(mem), engine_(g), steps_(engine_.steps()), output_(g.output) {
  torch::NoGradGuard no_grad;
  frames_ = images.size(0);
  SQ_CHECK(frames_ > 0, "seu: no images");
  CodeTrace trace;
  const torch::Tensor out = engine_.run(images, &trace);
  for (auto& t : trace) golden_[t.name] = t.codes.to(torch::kFloat32).contiguous();
  golden_[output_] = out.to(torch::kFloat32).contiguous();
  std::map<std::string, size_t> step_of_output;
  for (size_t i = 0; i < steps_.size(); ++i) step_of_output[steps_[i].output] = i;
  std::map<std::pair<std::string, FaultTarget>, int> space_of;
  for (size_t s = 0; s < mem_.spaces.size(); ++s) {
    const FaultSpace& sp = mem_.spaces[s];
    space_of[{sp.node, sp.target}] = static_cast<int>(s);
    if (!sp.is_memory()) stream_spaces_[graph_.node(sp.node).output].push_back(s);
  }
  for (size_t i = 0; i < steps_.size(); ++i) {
    if (steps_[i].op != OpType::MultiThreshold) continue;
    const Node& mt = graph_.node(steps_[i].name);
    auto u = std::make_unique<Unit>();
    u->name = mt.name;
    u->mt = &mt.mt.thresholds;
    u->out_value = mt.output;
    u->out_type = graph_.value(mt.output).type;
    u->mt_step = i;
    u->in_value = mt.inputs.at(0);
    const Node* conv = graph_.producer(mt.inputs[0]);
    if (conv && conv->op == OpType::Conv) {
      const ConvSpec& c = conv->conv;
      u->name = conv->name;
      u->conv = &c;
      u->in_value = conv->inputs.at(0);
      u->acc_bits = hls_accumulator_bits(graph_.value(conv->output).type);
      const IntType& x = graph_.value(conv->inputs[0]).type;
      const double wmax = c.weight_type().bipolar ? 1 : std::ldexp(1.0, c.weight_bits - 1);
      const double xmax = std::max(std::abs(static_cast<double>(x.min())), std::abs(static_cast<double>(x.max())));
      u->float32_exact = static_cast<double>(c.weights_per_channel()) * wmax * xmax <= std::ldexp(1.0, 24);
      u->conv_step = step_of_output.at(conv->output);
      const auto w = space_of.find({conv->name, FaultTarget::Weights});
      if (w != space_of.end()) u->weight_space = w->second;
    }
    const auto t = space_of.find({mt.name, FaultTarget::Thresholds});
    if (t != space_of.end()) u->threshold_space = t->second;
    if (u->weight_space >= 0) unit_of_space_[u->weight_space] = units_.size();
    if (u->threshold_space >= 0) unit_of_space_[u->threshold_space] = units_.size();
    unit_at_step_[i] = units_.size();
    units_.push_back(std::move(u));
  }
}

FaultSimulator::~FaultSimulator() = default;

torch::Tensor FaultSimulator::output_codes(const FaultEffect& e) const {
  torch::Tensor out = golden_output().clone();
  if (!e.changed_images.empty()) out.index_copy_(0, index_tensor(e.changed_images), e.changed_codes);
  return out;
}

torch::Tensor FaultSimulator::gather(const DirtyMap& dirty, const std::string& value,
                                     const std::vector<int64_t>& images) const {
  torch::Tensor out = golden_.at(value).index_select(0, index_tensor(images));
  const auto it = dirty.find(value);
  if (it == dirty.end()) return out;
  std::vector<int64_t> at, from;
  for (size_t j = 0; j < it->second.images.size(); ++j) {
    const auto pos = std::lower_bound(images.begin(), images.end(), it->second.images[j]);
    if (pos != images.end() && *pos == it->second.images[j]) {
      at.push_back(pos - images.begin());
      from.push_back(static_cast<int64_t>(j));
    }
  }
  if (!at.empty()) out.index_copy_(0, index_tensor(at), it->second.codes.index_select(0, index_tensor(from)));
  return out;
}

int64_t FaultSimulator::golden_element(size_t space, int64_t e) const {
  const auto it = unit_of_space_.find(space);
  SQ_CHECK(it != unit_of_space_.end(), "seu: memory space " << space << " belongs to no unit");
  const Unit& u = *units_[it->second];
  if (mem_.spaces[space].target == FaultTarget::Weights) return u.conv->codes.at(e);
  const int64_t levels = mem_.spaces[space].word_elements;
  return u.mt->thresholds.at(e / levels).at(e % levels);
}

FaultSimulator::Changes FaultSimulator::resolve(const std::vector<const Fault*>& active, const Protection& p,
                                                int64_t* corrected, int64_t* detected) const {
  Changes ch;
  // Upsets grouped by memory copy, then by ECC chunk (word, chunk) or element.
  std::map<std::pair<size_t, int>, std::map<std::pair<int64_t, int>, std::vector<int>>> groups;
  for (const Fault* f : active) {
    const FaultSpace& s = mem_.spaces[f->space];
    if (!s.is_memory()) continue;
    const bool ecc = p.ecc_on(s);
    if (!ecc) {  // the bit itself: word, then the element's bit in the word
      const int64_t word = f->bit / s.word_bits(), off = f->bit % s.word_bits();
      groups[{f->space, f->replica}][{word, -1}].push_back(static_cast<int>(off));
      continue;
    }
    const int64_t word = f->bit / s.ecc_word_bits();
    int64_t off = f->bit % s.ecc_word_bits();
    int chunk = 0;
    for (int d : ecc_chunks(s.word_bits())) {
      const int n = d + secded_check_bits(d);
      if (off < n) break;
      off -= n;
      ++chunk;
    }
    groups[{f->space, f->replica}][{word, chunk}].push_back(static_cast<int>(off));
  }
  for (const auto& [copy, words] : groups) {
    const FaultSpace& s = mem_.spaces[copy.first];
    auto golden_code = [&, space = copy.first](int64_t e) { return golden_element(space, e); };
    auto& changes = ch.by_space[copy];
    auto code = [&](int64_t e) {
      const auto it = changes.find(e);
      return it == changes.end() ? golden_code(e) : it->second;
    };
    // Flips bit `bit` of word `word` (word bit order: element 0 in the low bits).
    auto flip_word_bit = [&](int64_t word, int64_t bit) {
      const int64_t e = s.element_at(word, bit);
      changes[e] = s.flip(code(e), bit);
    };
    for (const auto& [where, bits] : words) {
      const auto [word, chunk] = where;
      if (chunk < 0) {
        for (int b : bits) flip_word_bit(word, b);
        continue;
      }
      const int64_t first = static_cast<int64_t>(chunk) * kEccChunkBits;
      const int d = ecc_chunks(s.word_bits()).at(chunk);
      const SecdedCode code_(d);
      uint64_t data = 0;
      for (int i = 0; i < d; ++i) {
        const int64_t bit = first + i;
        if ((raw_bits(s, golden_code(s.element_at(word, bit))) >> (bit % s.element_bits)) & 1) data |= uint64_t{1} << i;
      }
      EccWord w = code_.encode(data);
      for (int b : bits) code_.flip(w, b);
      EccStatus st;
      const uint64_t read = code_.decode(w, &st);
      if (st == EccStatus::Corrected && corrected) ++*corrected;
      if (st == EccStatus::Detected && detected) ++*detected;
      for (int i = 0; i < d; ++i)
        if (((read ^ data) >> i) & 1) flip_word_bit(word, first + i);
    }
  }
  // An element flipped back to its own code is no change.
  for (auto& [copy, changes] : ch.by_space)
    for (auto it = changes.begin(); it != changes.end();)
      it = it->second == golden_element(copy.first, it->first) ? changes.erase(it) : std::next(it);
  return ch;
}

torch::Tensor FaultSimulator::channel_outputs(const Unit& u, const torch::Tensor& in, const std::vector<int64_t>& channels,
                                              const std::map<int64_t, int64_t>* weights,
                                              const std::map<int64_t, int64_t>* thresholds) const {
  std::vector<torch::Tensor> outs;
  const int64_t levels = u.mt->channels() ? static_cast<int64_t>(u.mt->thresholds[0].size()) : 0;
  for (int64_t c : channels) {
    torch::Tensor acc;
    if (u.conv) {
      const ConvSpec& cs = *u.conv;
      const int64_t per = cs.weights_per_channel();
      std::vector<double> w(per);
      for (int64_t j = 0; j < per; ++j) w[j] = static_cast<double>(changed_or(weights, c * per + j, cs.codes.at(c * per + j)));
      const auto type = u.float32_exact ? torch::kFloat32 : torch::kFloat64;
      const torch::Tensor wt = torch::tensor(w, torch::kFloat64).reshape({1, cs.in_per_group, cs.kernel, cs.kernel}).to(type);
      const int64_t group = c / (cs.out_channels / cs.groups);
      const torch::Tensor x = in.slice(1, group * cs.in_per_group, (group + 1) * cs.in_per_group).to(type);
      acc = torch::conv2d(x, wt, {}, cs.stride, cs.pad).to(torch::kFloat64);
      // ap_int<acc_bits> arithmetic wraps: an upset weight can leave the exact range.
      const double lo = -std::ldexp(1.0, u.acc_bits - 1), span = std::ldexp(1.0, u.acc_bits);
      acc = torch::remainder(acc - lo, span) + lo;
    } else {
      acc = in.slice(1, c, c + 1).to(torch::kFloat64);
    }
    std::vector<double> row(levels);
    for (int64_t k = 0; k < levels; ++k) {
      row[k] = static_cast<double>(changed_or(thresholds, c * levels + k, u.mt->thresholds[c][k]));
    }
    // Every level is compared at once, so only the count matters, not the order.
    std::sort(row.begin(), row.end());
    const torch::Tensor t = torch::tensor(row, torch::kFloat64);
    const torch::Tensor fired = u.mt->increasing[c]
                                    ? torch::searchsorted(t, acc.contiguous(), false, /*right=*/true)
                                    : levels - torch::searchsorted(t, acc.contiguous(), false, /*right=*/false);
    outs.push_back((fired + u.mt->out_offset).to(torch::kFloat32));
  }
  return torch::cat(outs, 1);
}

void FaultSimulator::apply_stream_faults(const std::string& value, int64_t a, int64_t b,
                                         const std::vector<const Fault*>& active, DirtyMap& dirty) const {
  const auto it = stream_spaces_.find(value);
  if (it == stream_spaces_.end()) return;
  for (const Fault* f : active) {
    if (std::find(it->second.begin(), it->second.end(), f->space) == it->second.end()) continue;
    const FaultSpace& s = mem_.spaces[f->space];
    for (int64_t frame = std::max(a, f->first_frame); frame <= std::min(b - 1, f->last_frame); ++frame) {
      torch::Tensor row = gather(dirty, value, {frame}).contiguous();
      float* p = row.data_ptr<float>() + f->bit / s.element_bits;
      *p = static_cast<float>(s.flip(static_cast<int64_t>(*p), f->bit));
      Dirty& d = dirty[value];
      const auto pos = std::lower_bound(d.images.begin(), d.images.end(), frame);
      if (pos != d.images.end() && *pos == frame) {
        d.codes[pos - d.images.begin()].copy_(row[0]);
      } else {
        const int64_t at = pos - d.images.begin();
        d.images.insert(pos, frame);
        d.codes = d.codes.defined() ? torch::cat({d.codes.slice(0, 0, at), row, d.codes.slice(0, at)}, 0) : row;
      }
    }
  }
}

void FaultSimulator::simulate_segment(int64_t a, int64_t b, const std::vector<const Fault*>& active, const Changes& ch,
                                      const Protection& p, DirtyMap& dirty) const {
  for (size_t i = 0; i < steps_.size(); ++i) {
    const auto& st = steps_[i];
    switch (st.op) {
      case OpType::Quant:
      case OpType::Conv:  // a conv runs with its MultiThreshold, as one unit
        break;
      case OpType::Add: {
        std::vector<int64_t> d;
        for (const auto& in : st.inputs) {
          const auto it = dirty.find(in);
          if (it == dirty.end()) continue;
          std::vector<int64_t> u;
          std::set_union(d.begin(), d.end(), it->second.images.begin(), it->second.images.end(), std::back_inserter(u));
          d = std::move(u);
        }
        if (d.empty()) break;
        const torch::Tensor out = engine_.run_step(i, {gather(dirty, st.inputs[0], d), gather(dirty, st.inputs[1], d)})
                                      .to(torch::kFloat32)
                                      .contiguous();
        const auto rows = differing_rows(out, golden_.at(st.output).index_select(0, index_tensor(d)));
        if (rows.empty()) break;
        Dirty& nd = dirty[st.output];
        for (int64_t r : rows) nd.images.push_back(d[r]);
        nd.codes = out.index_select(0, index_tensor(rows));
        break;
      }
      case OpType::MultiThreshold: {
        const Unit& u = *units_[unit_at_step_.at(i)];
        const int copies = p.tmr.count(u.name) ? 3 : 1;
        // The output channels an upset element feeds, in any copy.
        std::set<int64_t> channel_set;
        for (int r = 0; r < copies; ++r) {
          if (const auto* w = ch.find(u.weight_space, r))
            for (const auto& [e, code] : *w) channel_set.insert(e / u.conv->weights_per_channel());
          if (const auto* t = ch.find(u.threshold_space, r))
            for (const auto& [e, code] : *t) channel_set.insert(e / mem_.spaces[u.threshold_space].word_elements);
        }
        const std::vector<int64_t> channels(channel_set.begin(), channel_set.end());
        const auto din = dirty.find(u.in_value);
        const std::vector<int64_t> d = din == dirty.end() ? std::vector<int64_t>{} : din->second.images;
        const torch::Tensor& gold = golden_.at(u.out_value);
        // The upset channels of `base` (the fault-free parameters' outputs on `in`),
        // replaced by each copy's and voted under TMR.
        auto upset_channels = [&](const torch::Tensor& in, const torch::Tensor& base_channels) {
          std::vector<torch::Tensor> copy_out;
          for (int r = 0; r < copies; ++r) {
            const auto* w = ch.find(u.weight_space, r);
            const auto* t = ch.find(u.threshold_space, r);
            copy_out.push_back(w || t ? channel_outputs(u, in, channels, w, t) : base_channels);
          }
          return copies == 3 ? vote(copy_out[0], copy_out[1], copy_out[2], u.out_type) : copy_out[0];
        };
        Dirty nd;
        std::vector<std::pair<int64_t, torch::Tensor>> rows;  // image, codes
        if (!channels.empty()) {
          // Frames with fault-free inputs: only the upset channels change.
          std::vector<int64_t> clean;
          for (int64_t f = a; f < b; ++f)
            if (!std::binary_search(d.begin(), d.end(), f)) clean.push_back(f);
          if (!clean.empty()) {
            const torch::Tensor idx = index_tensor(clean), cidx = index_tensor(channels);
            // Without differing inputs the frames are [a, b): views, no copies.
            const bool all = d.empty();
            const torch::Tensor in = all ? golden_.at(u.in_value).slice(0, a, b) : golden_.at(u.in_value).index_select(0, idx);
            const torch::Tensor gold_c = (all ? gold.slice(0, a, b) : gold.index_select(0, idx)).index_select(1, cidx);
            const torch::Tensor out_c = upset_channels(in, gold_c);
            for (int64_t r : differing_rows(out_c, gold_c)) {
              torch::Tensor row = gold[clean[r]].unsqueeze(0).clone();
              row.index_copy_(1, cidx, out_c.slice(0, r, r + 1));
              rows.push_back({clean[r], row});
            }
          }
        }
        if (!d.empty()) {  // frames whose inputs differ: the whole unit, then its upset channels
          const torch::Tensor in = gather(dirty, u.in_value, d);
          torch::Tensor out = u.conv ? engine_.run_step(u.mt_step, {engine_.run_step(u.conv_step, {in})}, true)
                                     : engine_.run_step(u.mt_step, {in});
          out = out.to(torch::kFloat32).contiguous();
          if (!channels.empty()) {
            const torch::Tensor cidx = index_tensor(channels);
            out.index_copy_(1, cidx, upset_channels(in, out.index_select(1, cidx)));
          }
          for (int64_t r : differing_rows(out, gold.index_select(0, index_tensor(d))))
            rows.push_back({d[r], out.slice(0, r, r + 1)});
        }
        if (!rows.empty()) {
          std::sort(rows.begin(), rows.end(), [](const auto& x, const auto& y) { return x.first < y.first; });
          std::vector<torch::Tensor> t;
          for (auto& [img, row] : rows) {
            nd.images.push_back(img);
            t.push_back(row);
          }
          nd.codes = torch::cat(t, 0);
          dirty[u.out_value] = std::move(nd);
        }
        break;
      }
      case OpType::BatchNorm:
        SQ_FAIL("seu: batch norm '" << st.name << "' in the integer graph");
    }
    if (st.op != OpType::Conv) apply_stream_faults(st.output, a, b, active, dirty);
  }
}

FaultEffect FaultSimulator::run(const std::vector<Fault>& faults, const Protection& p) const {
  torch::NoGradGuard no_grad;
  std::vector<Fault> fs;
  for (const Fault& f : faults) {
    SQ_CHECK(f.space < mem_.spaces.size(), "seu: fault space " << f.space << " of " << mem_.spaces.size());
    const FaultSpace& s = mem_.spaces[f.space];
    SQ_CHECK(f.bit >= 0 && f.bit < s.stored_bits(p.ecc_on(s)),
             "seu: bit " << f.bit << " outside " << s.unit << " " << fault_target_name(s.target) << " ("
                         << s.stored_bits(p.ecc_on(s)) << " bits)");
    SQ_CHECK(f.replica >= 0 && f.replica < p.copies(s),
             "seu: copy " << f.replica << " of " << s.unit << " (" << p.copies(s) << " copies)");
    Fault c = f;
    c.first_frame = std::max<int64_t>(0, f.first_frame);
    c.last_frame = std::min(frames_ - 1, f.last_frame);
    if (c.first_frame <= c.last_frame) fs.push_back(c);
  }
  FaultEffect e;
  std::vector<const Fault*> all;
  for (const Fault& f : fs) all.push_back(&f);
  const Changes all_changes = resolve(all, p, &e.ecc_corrected, &e.ecc_detected);
  // Frames split where a fault appears or goes: within a segment the same faults are present.
  std::vector<int64_t> cuts{0, frames_};
  for (const Fault& f : fs) {
    cuts.push_back(f.first_frame);
    cuts.push_back(f.last_frame + 1);
  }
  std::sort(cuts.begin(), cuts.end());
  cuts.erase(std::unique(cuts.begin(), cuts.end()), cuts.end());
  std::vector<int64_t> images;
  std::vector<torch::Tensor> codes;
  for (size_t k = 0; k + 1 < cuts.size(); ++k) {
    const int64_t a = cuts[k], b = cuts[k + 1];
    std::vector<const Fault*> active;
    for (const Fault& f : fs)
      if (f.first_frame <= a && f.last_frame >= b - 1) active.push_back(&f);
    if (active.empty()) continue;
    DirtyMap dirty;
    if (active.size() == all.size())  // every fault present (K persistent upsets: the only segment)
      simulate_segment(a, b, active, all_changes, p, dirty);
    else
      simulate_segment(a, b, active, resolve(active, p, nullptr, nullptr), p, dirty);
    const auto it = dirty.find(output_);
    if (it == dirty.end()) continue;
    images.insert(images.end(), it->second.images.begin(), it->second.images.end());
    codes.push_back(it->second.codes);
  }
  if (!images.empty()) {
    e.changed_images = images;
    e.changed_codes = torch::cat(codes, 0);
    e.codes_changed = e.changed_codes.ne(golden_output().index_select(0, index_tensor(images))).sum().item<int64_t>();
  }
  return e;
}

}  // namespace sq
