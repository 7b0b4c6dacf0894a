#include "seu/design_memories.h"

#include <algorithm>
#include <map>

#include "seu/secded.h"
#include "util/error.h"

namespace sq {

const char* fault_target_name(FaultTarget t) {
  switch (t) {
    case FaultTarget::Weights: return "weights";
    case FaultTarget::Thresholds: return "thresholds";
    case FaultTarget::Activations: return "activations";
  }
  return "?";
}

FaultTarget parse_fault_target(const std::string& name) {
  for (FaultTarget t : {FaultTarget::Weights, FaultTarget::Thresholds, FaultTarget::Activations})
    if (name == fault_target_name(t)) return t;
  SQ_FAIL("fault target '" << name << "': allowed weights, thresholds, activations");
}

int64_t FaultSpace::ecc_word_bits() const {
  int64_t bits = 0;
  for (int d : ecc_chunks(word_bits())) bits += d + secded_check_bits(d);
  return bits;
}

int64_t FaultSpace::stored_bits(bool ecc) const {
  return ecc && is_memory() ? words() * ecc_word_bits() : data_bits();
}

uint64_t raw_bits(const FaultSpace& s, int64_t code) {
  if (s.bipolar) return code > 0 ? 1 : 0;
  return static_cast<uint64_t>(code) & ((uint64_t{1} << s.element_bits) - 1);
}

int64_t code_of_raw(const FaultSpace& s, uint64_t raw) {
  if (s.bipolar) return raw & 1 ? 1 : -1;
  const int b = s.element_bits;
  raw &= (uint64_t{1} << b) - 1;
  if (s.is_signed && (raw >> (b - 1)) & 1) return static_cast<int64_t>(raw) - (int64_t{1} << b);
  return static_cast<int64_t>(raw);
}

int64_t FaultSpace::flip(int64_t code, int64_t b) const {
  return code_of_raw(*this, raw_bits(*this, code) ^ (uint64_t{1} << (b % element_bits)));
}

namespace {

FaultSpace stream_space(const ExportGraph& g, const std::string& unit, const std::string& node) {
  const Value& v = g.value(g.node(node).output);
  SQ_CHECK(v.typed, "seu: value '" << v.name << "' has no integer datatype");
  FaultSpace s;
  s.unit = unit;
  s.target = FaultTarget::Activations;
  s.node = node;
  s.element_bits = v.type.bits;
  s.is_signed = v.type.is_signed;
  s.bipolar = v.type.bipolar;
  s.elements = 1;
  for (int64_t d : v.shape) s.elements *= d;
  return s;
}

// The weight ROMs of an MVAU / VVAU, word by word as the HLS generator packs them.
FaultSpace weight_space(const ExportGraph& g, const FoldedUnit& fu) {
  const Unit& u = fu.unit;
  const Node& conv = g.node(u.name);
  const ConvSpec& c = conv.conv;
  const bool vvau = u.kind == UnitKind::VVAU;
  FaultSpace s;
  s.unit = u.name;
  s.target = FaultTarget::Weights;
  s.node = conv.name;
  s.bipolar = c.weight_type().bipolar;
  s.element_bits = s.bipolar ? 1 : c.weight_bits;
  s.is_signed = !s.bipolar;
  s.elements = static_cast<int64_t>(c.codes.size());
  const int64_t k2 = u.kernel * u.kernel, pe = fu.folding.pe, simd = fu.folding.simd;
  const int64_t rows = vvau ? u.channels : u.mh(), cols = vvau ? k2 : u.mw();
  s.word_elements = simd;
  s.order.reserve(s.elements);
  for (int64_t p = 0; p < pe; ++p)
    for (int64_t f = 0; f < rows / pe; ++f)
      for (int64_t t = 0; t < cols / simd; ++t)
        for (int64_t l = 0; l < simd; ++l) {
          const int64_t row = f * pe + p, col = t * simd + l;
          s.order.push_back(vvau ? row * k2 + col : row * c.weights_per_channel() + (col % u.channels) * k2 + col / u.channels);
        }
  SQ_CHECK(static_cast<int64_t>(s.order.size()) == s.elements,
           "seu: unit '" << u.name << "': " << s.order.size() << " weights in its ROMs, " << s.elements << " in the graph");
  return s;
}

FaultSpace threshold_space(const ExportGraph& g, const std::string& unit, const Node& mt) {
  const MultiThreshold& m = mt.mt.thresholds;
  FaultSpace s;
  s.unit = unit;
  s.target = FaultTarget::Thresholds;
  s.node = mt.name;
  s.element_bits = threshold_bits(m);
  s.is_signed = true;
  s.word_elements = m.channels() ? static_cast<int64_t>(m.thresholds[0].size()) : 0;
  s.elements = m.channels() * s.word_elements;
  s.order.resize(s.elements);
  for (int64_t i = 0; i < s.elements; ++i) s.order[i] = i;
  return s;
}

}  // namespace

DesignMemories design_memories(const ExportGraph& g, const FoldingPlan& plan) {
  SQ_CHECK(g.streamlined, "seu: the export graph is not streamlined");
  DesignMemories d;
  d.folding = plan;
  auto add_unit = [&](const std::string& unit, std::vector<FaultSpace> spaces) {
    for (auto& s : spaces) {
      s.unit_index = static_cast<int>(d.units.size());
      d.spaces.push_back(std::move(s));
    }
    d.units.push_back(unit);
  };
  for (const Node& n : g.nodes)  // the input quantizer's stream into the first unit
    if (n.op == OpType::Quant) add_unit(n.name, {stream_space(g, n.name, n.name)});
  for (const FoldedUnit& fu : plan.units) {
    const Unit& u = fu.unit;
    switch (u.kind) {
      case UnitKind::MVAU:
      case UnitKind::VVAU: {
        const Node& mt = *g.consumers(g.node(u.name).output).at(0);
        SQ_CHECK(mt.op == OpType::MultiThreshold, "seu: conv '" << u.name << "' is not followed by a MultiThreshold");
        add_unit(u.name, {weight_space(g, fu), threshold_space(g, u.name, mt), stream_space(g, u.name, mt.name)});
        break;
      }
      case UnitKind::Thresholding:
        add_unit(u.name, {threshold_space(g, u.name, g.node(u.name)), stream_space(g, u.name, u.name)});
        break;
      case UnitKind::AddStreams:
        add_unit(u.name, {stream_space(g, u.name, u.name)});
        break;
      case UnitKind::DuplicateStreams:
        break;  // copies a stream: its faults are its producer's stream's
    }
  }
  return d;
}

}  // namespace sq
