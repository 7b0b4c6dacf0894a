// What a single-event upset can hit in the exported dataflow design, per unit (layer),
// laid out as the HLS generator lays it out (export/hls/codegen.h):
//   weights      an MVAU / VVAU's weight ROMs: one per PE, each word SIMD weights of one
//                output channel (MVAU column (ky k + kx) C + ic, VVAU kernel position),
//                W bits each in two's complement (1 bit for bipolar, 1 = +1);
//   thresholds   its threshold memory (or a Thresholding unit's): one word per channel,
//                its levels, each threshold_bits(mt) bits in two's complement;
//   activations  the codes a unit writes onto its output stream (the FIFO to the next
//                unit), per frame, of the output datatype's bits.
// Under ECC a memory word is cut into chunks of at most 64 data bits, each its own
// SECDED codeword (seu/secded.h): the upsets then land on codeword bits, check bits
// included. Under TMR the unit's memories are held three times.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "export/ir/graph.h"
#include "export/dataflow/folding.h"

namespace sq {

enum class FaultTarget { Weights, Thresholds, Activations };
const char* fault_target_name(FaultTarget t);  // "weights", "thresholds", "activations"
// Errors name the value and what is allowed.
FaultTarget parse_fault_target(const std::string& name);

struct FaultSpace {
  std::string unit;    // the dataflow unit (a layer name, or the input quantizer's)
  int unit_index = 0;  // its position among the spaces' units, in dataflow order
  FaultTarget target = FaultTarget::Weights;
  std::string node;    // the graph node holding it: Conv (weights), MultiThreshold
                       // (thresholds), or the node whose output value streams (activations)
  int element_bits = 0;
  bool is_signed = true, bipolar = false;
  int64_t elements = 0;       // weights, thresholds, or codes per frame
  // Memories: the elements word by word (indices into the node's codes / [C][L]
  // thresholds), word_elements per word, element 0 of a word in its low bits.
  std::vector<int64_t> order;
  int64_t word_elements = 0;
  bool is_memory() const { return target != FaultTarget::Activations; }
  int64_t word_bits() const { return word_elements * element_bits; }
  int64_t words() const { return word_elements ? elements / word_elements : 0; }
  int64_t data_bits() const { return elements * element_bits; }
  // Codeword bits of one word under ECC (chunks of up to 64 data bits, each + check bits).
  int64_t ecc_word_bits() const;
  // Bits an upset can land on in one copy: data bits, or codeword bits under ECC.
  int64_t stored_bits(bool ecc) const;
  // The memory element holding bit `bit` of word `word`.
  int64_t element_at(int64_t word, int64_t bit) const { return order[word * word_elements + bit / element_bits]; }
  // The element holding data bit `bit` of the whole memory (no ECC), and that bit of it.
  int64_t element_of_bit(int64_t bit) const { return element_at(bit / word_bits(), bit % word_bits()); }
  // `code` with bit `b` of its stored form flipped.
  int64_t flip(int64_t code, int64_t b) const;
};

// The element's code as stored (two's complement in element_bits; bipolar: 1 = +1) and back.
uint64_t raw_bits(const FaultSpace& s, int64_t code);
int64_t code_of_raw(const FaultSpace& s, uint64_t raw);

struct DesignMemories {
  std::vector<FaultSpace> spaces;  // per unit in dataflow order: weights, thresholds, activations
  std::vector<std::string> units;  // the units that have spaces, in that order
  FoldingPlan folding;             // the folding the layout follows
};

// Every fault space of the design folded by `plan` (the plan of export --format hls).
DesignMemories design_memories(const ExportGraph& streamlined, const FoldingPlan& plan);

}  // namespace sq
