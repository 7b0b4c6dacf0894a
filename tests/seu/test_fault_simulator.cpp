#include <gtest/gtest.h>
#include <torch/torch.h>

#include <algorithm>
#include <map>
#include <random>
#include <set>

#include "seu/campaign.h"
#include "seu/fault_simulator.h"
#include "seu/secded.h"
#include "seu/seu_fixture.h"
#include "support/test_support.h"
#include "util/random.h"

namespace {

using sq::test::error_of;

using sq::Fault;
using sq::FaultTarget;
using sq::test::bit_of;
using sq::test::seu_fixture;
using sq::test::space_index;

const sq::Node& consumer_mt(const sq::ExportGraph& g, const std::string& conv) {
  return *g.consumers(g.node(conv).output).at(0);
}

// The whole faulty design on every frame, without the simulator's shortcuts: for each
// frame the graph with the memory upsets present then (rows re-sorted: a MultiThreshold
// counts the levels that fire, whatever their order), run step by step by the fast
// engine, each stream upset flipping its code after its value is computed.
torch::Tensor brute_force(const sq::ExportGraph& g, const sq::DesignMemories& mem, const torch::Tensor& images,
                          const std::vector<Fault>& faults) {
  std::vector<torch::Tensor> outs;
  for (int64_t frame = 0; frame < images.size(0); ++frame) {
    sq::ExportGraph fg = g;
    for (const Fault& f : faults) {
      const sq::FaultSpace& s = mem.spaces[f.space];
      if (!s.is_memory() || frame < f.first_frame || frame > f.last_frame) continue;
      const int64_t e = s.element_of_bit(f.bit);
      for (auto& n : fg.nodes) {
        if (n.name != s.node) continue;
        int64_t& code = s.target == FaultTarget::Weights ? n.conv.codes[e]
                                                         : n.mt.thresholds.thresholds[e / s.word_elements][e % s.word_elements];
        code = s.flip(code, f.bit);
      }
    }
    for (auto& n : fg.nodes)
      if (n.op == sq::OpType::MultiThreshold)
        for (auto& row : n.mt.thresholds.thresholds) std::sort(row.begin(), row.end());
    const sq::FastIntGraphEngine engine(fg);
    std::map<std::string, torch::Tensor> values{{fg.input, images.slice(0, frame, frame + 1)}};
    const auto steps = engine.steps();
    for (size_t i = 0; i < steps.size(); ++i) {
      std::vector<torch::Tensor> in;
      for (const auto& name : steps[i].inputs) in.push_back(values.at(name));
      torch::Tensor y = engine.run_step(i, in).to(torch::kFloat32).contiguous();
      for (const Fault& f : faults) {
        const sq::FaultSpace& s = mem.spaces[f.space];
        if (s.is_memory() || frame < f.first_frame || frame > f.last_frame) continue;
        if (g.node(s.node).output != steps[i].output) continue;
        float* p = y.data_ptr<float>() + f.bit / s.element_bits;
        *p = static_cast<float>(s.flip(static_cast<int64_t>(*p), f.bit));
      }
      values[steps[i].output] = y;
    }
    outs.push_back(values.at(fg.output));
  }
  return torch::cat(outs, 0);
}

// Whether the weight upsets keep every accumulator inside the conv's datatype (the
// brute force has no ap_int wrap-around).
bool accumulators_in_range(const sq::ExportGraph& g, const sq::DesignMemories& mem, const std::vector<Fault>& faults) {
  std::map<std::string, std::vector<int64_t>> codes;
  for (const Fault& f : faults) {
    const sq::FaultSpace& s = mem.spaces[f.space];
    if (s.target != FaultTarget::Weights) continue;
    auto& c = codes.emplace(s.node, g.node(s.node).conv.codes).first->second;
    const int64_t e = s.element_of_bit(f.bit);
    c[e] = s.flip(c[e], f.bit);
  }
  for (const auto& [conv, c] : codes) {
    const sq::Node& n = g.node(conv);
    const sq::IntType& acc = g.value(n.output).type;
    const int64_t per = n.conv.weights_per_channel();
    for (int64_t oc = 0; oc < n.conv.out_channels; ++oc) {
      const std::vector<int64_t> row(c.begin() + oc * per, c.begin() + (oc + 1) * per);
      const sq::AccRange r = sq::accumulator_range(row, g.value(n.inputs[0]).type);
      if (r.lo < acc.min() || r.hi > acc.max()) return false;
    }
  }
  return true;
}

TEST(FaultSpace, FlipsTheStoredBitsByHand) {
  sq::FaultSpace s;
  s.element_bits = 3;  // INT3: 011 -> 111 = -1, 101 = -3 -> 100 = -4
  EXPECT_EQ(s.flip(3, 2), -1);
  EXPECT_EQ(s.flip(-3, 0), -4);
  s.is_signed = false;
  s.element_bits = 4;  // UINT4: 0101 -> 1101
  EXPECT_EQ(s.flip(5, 3), 13);
  s.bipolar = true;
  s.element_bits = 1;  // BIPOLAR: 1 = +1
  EXPECT_EQ(s.flip(1, 0), -1);
  EXPECT_EQ(s.flip(-1, 0), 1);
  // Words: SIMD 2 elements of 3 bits, stored in the order the ROM packs them.
  sq::FaultSpace w;
  w.element_bits = 3;
  w.word_elements = 2;
  w.elements = 4;
  w.order = {2, 0, 3, 1};
  EXPECT_EQ(w.element_of_bit(0), 2);
  EXPECT_EQ(w.element_of_bit(5), 0);
  EXPECT_EQ(w.element_of_bit(6), 3);
  EXPECT_EQ(w.element_of_bit(11), 1);
}

TEST(FaultSimulator, TheFaultFreeDesignIsNotConstant) {
  const auto& f = seu_fixture();
  const torch::Tensor out = f.sim->golden_output();
  EXPECT_GT(std::get<0>(torch::_unique(out)).numel(), 8);  // many distinct codes
  const auto poses = f.readout->poses(out);
  std::set<double> xs;
  for (const auto& p : poses) xs.insert(p.t.x());
  EXPECT_EQ(xs.size(), poses.size());  // every frame its own pose
  // Spaces of every kind, layouts as the folding packs them.
  std::set<std::string> kinds;
  int bipolar = 0;
  for (const auto& s : f.memories.spaces) {
    kinds.insert(sq::fault_target_name(s.target));
    bipolar += s.bipolar;
    if (s.is_memory()) {
      EXPECT_EQ(static_cast<int64_t>(s.order.size()), s.elements) << s.unit;
    }
  }
  EXPECT_EQ(kinds.size(), 3u);
  EXPECT_EQ(bipolar, 2);  // the two binarized layers' weights
}

TEST(FaultSimulator, AWeightUpsetChangesExactlyTheOutputsTheHandComputationGives) {
  const auto& f = seu_fixture();
  const sq::ExportGraph& g = f.graph;
  // The last conv: its MultiThreshold's output is the design's output.
  const sq::Node* last = nullptr;
  for (const auto& n : g.nodes)
    if (n.op == sq::OpType::Conv && consumer_mt(g, n.name).output == g.output) last = &n;
  ASSERT_NE(last, nullptr);
  const sq::ConvSpec& c = last->conv;
  ASSERT_EQ(c.kernel, 1);
  ASSERT_EQ(c.groups, 1);
  const sq::MultiThreshold& mt = consumer_mt(g, last->name).mt.thresholds;
  const sq::IntType acc_type = g.value(last->output).type;
  const int acc_bits = acc_type.bits + (acc_type.is_signed ? 0 : 1);
  // The conv's input codes, from a fault-free run.
  sq::CodeTrace trace;
  sq::FastIntGraphEngine(g).run(f.images, &trace);
  torch::Tensor x;
  for (const auto& t : trace)
    if (t.name == last->inputs[0]) x = t.codes.to(torch::kInt64).contiguous();
  ASSERT_TRUE(x.defined());
  const int64_t n = x.size(0), ic_n = x.size(1), h = x.size(2), w = x.size(3);
  const auto* xp = x.data_ptr<int64_t>();
  const size_t space = space_index(f.memories, last->name, FaultTarget::Weights);
  const sq::FaultSpace& s = f.memories.spaces[space];
  const torch::Tensor gold = f.sim->golden_output().to(torch::kInt64);
  // The three channels with the most non-zero codes (a channel that never leaves 0 may
  // absorb an upset).
  std::vector<std::pair<int64_t, int64_t>> busy;
  for (int64_t oc = 0; oc < c.out_channels; ++oc)
    busy.push_back({-gold.select(1, oc).ne(0).sum().item<int64_t>(), oc});
  std::sort(busy.begin(), busy.end());
  int checked = 0;
  int64_t sign_changed = 0;
  for (int64_t oc : {busy[0].second, busy[1].second, busy[2].second}) {
    for (int b : {s.element_bits - 1, 0}) {  // the sign bit, then the least significant
      // The input channel with the most non-zero codes: the upset is seen most there.
      int64_t ic = 0, best = -1;
      for (int64_t i = 0; i < ic_n; ++i) {
        int64_t nz = 0;
        for (int64_t k = 0; k < n * h * w; ++k) nz += xp[((k / (h * w)) * ic_n + i) * h * w + k % (h * w)] != 0;
        if (nz > best) best = nz, ic = i;
      }
      const int64_t e = oc * c.weights_per_channel() + ic;
      const int64_t old = c.codes[e];
      const int64_t upset = s.flip(old, b);
      // By hand: channel oc's accumulator gains (upset - old) x[ic], wrapped to acc_bits,
      // and its thresholds give the new code; every other code stays.
      torch::Tensor expect = gold.clone();
      auto* ep = expect.data_ptr<int64_t>();
      const int64_t oc_n = expect.size(1);
      int64_t changed = 0;
      for (int64_t img = 0; img < n; ++img)
        for (int64_t p = 0; p < h * w; ++p) {
          int64_t acc = 0;
          for (int64_t i = 0; i < ic_n; ++i) acc += c.codes[oc * c.weights_per_channel() + i] * xp[(img * ic_n + i) * h * w + p];
          ASSERT_EQ(mt.apply(static_cast<int>(oc), acc), ep[(img * oc_n + oc) * h * w + p]);  // the hand sum is the design's
          int64_t a = acc + (upset - old) * xp[(img * ic_n + ic) * h * w + p];
          const int64_t span = int64_t{1} << acc_bits, lo = -(span / 2);
          a = ((a - lo) % span + span) % span + lo;
          const int64_t code = mt.apply(static_cast<int>(oc), a);
          changed += code != ep[(img * oc_n + oc) * h * w + p];
          ep[(img * oc_n + oc) * h * w + p] = code;
        }
      Fault fault;
      fault.space = space;
      fault.bit = bit_of(s, e, b);
      fault.last_frame = n - 1;
      const sq::FaultEffect eff = f.sim->run({fault}, {});
      EXPECT_TRUE(torch::equal(f.sim->output_codes(eff).to(torch::kInt64), expect)) << "oc " << oc << " bit " << b;
      EXPECT_EQ(eff.codes_changed, changed);
      if (b == s.element_bits - 1) sign_changed += changed;
      ++checked;
    }
  }
  EXPECT_EQ(checked, 6);
  // Not vacuous: sign flips show. (One channel may still absorb its flip where its
  // thresholds clip; which one depends on the CPU's float rounding of the model.)
  EXPECT_GT(sign_changed, 0);
}

TEST(FaultSimulator, EqualsTheWholeFaultyDesignRunOnEveryFrame) {
  const auto& f = seu_fixture();
  const auto& mem = f.memories;
  std::mt19937_64 rng(77);
  int compared = 0, changed = 0, by_target[3] = {0, 0, 0};
  for (int trial = 0; compared < 36 && trial < 400; ++trial) {
    std::vector<Fault> faults;
    const int count = 1 + static_cast<int>(sq::draw_below(rng, 3));
    for (int k = 0; k < count; ++k) {
      Fault x;
      x.space = sq::draw_below(rng, mem.spaces.size());
      const auto& s = mem.spaces[x.space];
      x.bit = static_cast<int64_t>(sq::draw_below(rng, s.stored_bits(false)));
      // Upsets of the sign / high bits make changes likely; any bit is legal.
      if (sq::draw_below(rng, 2) && !s.bipolar) x.bit = x.bit - x.bit % s.element_bits + s.element_bits - 1;
      x.first_frame = static_cast<int64_t>(sq::draw_below(rng, 10));
      x.last_frame = s.is_memory() && sq::draw_below(rng, 2) ? 9 : x.first_frame;
      faults.push_back(x);
    }
    if (!accumulators_in_range(f.graph, mem, faults)) continue;
    const sq::FaultEffect e = f.sim->run(faults, {});
    const torch::Tensor expect = brute_force(f.graph, mem, f.images, faults);
    ASSERT_TRUE(torch::equal(f.sim->output_codes(e), expect)) << "trial " << trial;
    const int64_t differ = expect.ne(f.sim->golden_output()).sum().item<int64_t>();
    EXPECT_EQ(e.codes_changed, differ);
    changed += e.output_changed();
    for (const auto& x : faults) ++by_target[static_cast<int>(mem.spaces[x.space].target)];
    ++compared;
  }
  EXPECT_EQ(compared, 36);
  EXPECT_GT(changed, 5);  // not only masked upsets
  for (int t = 0; t < 3; ++t) EXPECT_GT(by_target[t], 0) << t;
}

TEST(FaultSimulator, EccCorrectsEverySingleUpsetAndDetectsTwoInAWord) {
  const auto& f = seu_fixture();
  const auto& mem = f.memories;
  sq::Protection ecc;
  for (const auto& s : mem.spaces)
    if (s.is_memory()) ecc.ecc.insert(s.unit);
  std::mt19937_64 rng(5);
  int check_bits = 0;
  for (int trial = 0; trial < 300; ++trial) {
    size_t space;
    do space = sq::draw_below(rng, mem.spaces.size());
    while (!mem.spaces[space].is_memory());
    const auto& s = mem.spaces[space];
    Fault x;
    x.space = space;
    x.bit = static_cast<int64_t>(sq::draw_below(rng, s.stored_bits(true)));
    x.last_frame = 9;
    int64_t off = x.bit % s.ecc_word_bits();  // within its word: which chunk, data or check bit
    for (int d : sq::ecc_chunks(s.word_bits())) {
      const int n = d + sq::secded_check_bits(d);
      if (off < n) {
        check_bits += off >= d;
        break;
      }
      off -= n;
    }
    const sq::FaultEffect e = f.sim->run({x}, ecc);
    EXPECT_EQ(e.ecc_corrected, 1) << s.unit << " bit " << x.bit;
    EXPECT_EQ(e.ecc_detected, 0);
    EXPECT_FALSE(e.output_changed()) << s.unit << " " << sq::fault_target_name(s.target) << " bit " << x.bit;
  }
  EXPECT_GT(check_bits, 0);
  // Two upsets in one chunk: flagged, and the data passes as read (what the same two data
  // bits do without ECC).
  const size_t space = space_index(mem, mem.spaces[1].unit, FaultTarget::Weights);
  const auto& s = mem.spaces[space];
  std::vector<Fault> two(2);
  for (int k = 0; k < 2; ++k) {
    two[k].space = space;
    two[k].bit = k;  // data bits 0 and 1 of the first word's first chunk
    two[k].last_frame = 9;
  }
  ASSERT_GE(s.word_bits(), 2);
  const sq::FaultEffect flagged = f.sim->run(two, ecc);
  EXPECT_EQ(flagged.ecc_detected, 1);
  const sq::FaultEffect raw = f.sim->run(two, {});
  EXPECT_TRUE(torch::equal(f.sim->output_codes(flagged), f.sim->output_codes(raw)));
}

TEST(FaultSimulator, TmrMasksAnyUpsetsConfinedToOneCopyButNotTheSameUpsetInTwo) {
  const auto& f = seu_fixture();
  const auto& mem = f.memories;
  sq::Protection tmr;
  for (const auto& s : mem.spaces)
    if (s.is_memory()) tmr.tmr.insert(s.unit);
  std::mt19937_64 rng(9);
  int would_change = 0;
  for (int trial = 0; trial < 60; ++trial) {
    // Up to 6 upsets in the memories of one unit's copy `r`.
    size_t first;
    do first = sq::draw_below(rng, mem.spaces.size());
    while (!mem.spaces[first].is_memory());
    const std::string unit = mem.spaces[first].unit;
    const int r = static_cast<int>(sq::draw_below(rng, 3));
    std::vector<Fault> faults;
    for (int k = 0, n = 1 + static_cast<int>(sq::draw_below(rng, 6)); k < n; ++k) {
      size_t sp;
      do sp = sq::draw_below(rng, mem.spaces.size());
      while (mem.spaces[sp].unit != unit || !mem.spaces[sp].is_memory());
      Fault x;
      x.space = sp;
      x.replica = r;
      x.bit = static_cast<int64_t>(sq::draw_below(rng, mem.spaces[sp].stored_bits(false)));
      x.bit = x.bit - x.bit % mem.spaces[sp].element_bits + mem.spaces[sp].element_bits - 1;  // high bits
      x.last_frame = 9;
      faults.push_back(x);
    }
    const sq::FaultEffect e = f.sim->run(faults, tmr);
    EXPECT_FALSE(e.output_changed()) << unit << " copy " << r;
    std::vector<Fault> plain = faults;
    for (auto& x : plain) x.replica = 0;
    would_change += f.sim->run(plain, {}).output_changed();
  }
  EXPECT_GT(would_change, 10);  // the same upsets unprotected do change the output
  // The same upset in two copies outvotes the third.
  const sq::Node* last = nullptr;
  for (const auto& n : f.graph.nodes)
    if (n.op == sq::OpType::Conv) last = &n;
  const size_t space = space_index(mem, last->name, FaultTarget::Weights);
  Fault x;
  x.space = space;
  x.bit = mem.spaces[space].element_bits - 1;
  x.last_frame = 9;
  const sq::FaultEffect alone = f.sim->run({x}, {});
  ASSERT_TRUE(alone.output_changed());
  Fault y = x;
  y.replica = 1;
  const sq::FaultEffect both = f.sim->run({x, y}, tmr);
  EXPECT_TRUE(torch::equal(f.sim->output_codes(both), f.sim->output_codes(alone)));
  EXPECT_FALSE(f.sim->run({x}, tmr).output_changed());
}

TEST(FaultSimulator, TransientUpsetsChangeOnlyTheirFrame) {
  const auto& f = seu_fixture();
  const size_t space = space_index(f.memories, f.memories.spaces.back().unit, FaultTarget::Activations);
  Fault x;
  x.space = space;
  x.bit = f.memories.spaces[space].element_bits - 1;
  x.first_frame = x.last_frame = 4;
  const sq::FaultEffect e = f.sim->run({x}, {});
  ASSERT_EQ(e.changed_images, std::vector<int64_t>{4});
  EXPECT_EQ(e.codes_changed, 1);  // the output stream's own code
  Fault bad = x;
  bad.bit = f.memories.spaces[space].stored_bits(false);
  EXPECT_NE(error_of([&] { f.sim->run({bad}, {}); }).find("outside"), std::string::npos);
}

}  // namespace
