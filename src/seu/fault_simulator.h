// Fault simulation on the integer design: the fault-free run of every image is kept
// (every value's codes, from the fast integer engine), and a set of upsets is then
// evaluated differentially, unit by unit in dataflow order, on the images it reaches:
//   a memory upset changes an element of a unit's weight or threshold memory (through
//   the SECDED decoder when the memory has ECC); only the output channels that element
//   feeds are recomputed, with the upset contents, for every frame it is present in;
//   the accumulator wraps at the HLS design's ap_int width, as the hardware's does;
//   a stream upset flips a bit of one code on a unit's output stream in one frame;
//   a unit under TMR runs three copies, each with its own memories' upsets, and votes
//   bit by bit on every output code;
//   downstream units recompute only images whose inputs differ from the fault-free run,
//   and an image whose value equals it again is dropped (the upset was masked there).
// The result is bit-identical to running the whole faulty design on every image, at a
// fraction of the cost (tests compare the two).
#pragma once

#include <torch/types.h>

#include <map>
#include <memory>
#include <set>
#include <string>
#include <vector>

#include "export/engine/fast_int_graph_engine.h"
#include "export/ir/graph.h"
#include "seu/design_memories.h"

namespace sq {

struct Fault {
  size_t space = 0;    // index into DesignMemories::spaces
  int64_t bit = 0;     // among the space's stored bits of one copy (FaultSpace::stored_bits)
  int replica = 0;     // the copy it hits under TMR (0..2), else 0
  int64_t first_frame = 0, last_frame = 0;  // the frames it is present in, inclusive
};

struct Protection {
  std::set<std::string> ecc;  // units whose weight and threshold memories hold SECDED words
  std::set<std::string> tmr;  // units held three times, their output codes voted bitwise
  bool ecc_on(const FaultSpace& s) const { return s.is_memory() && ecc.count(s.unit) > 0; }
  bool tmr_on(const FaultSpace& s) const { return s.is_memory() && tmr.count(s.unit) > 0; }
  int copies(const FaultSpace& s) const { return tmr_on(s) ? 3 : 1; }
};

struct FaultEffect {
  // ECC chunks that corrected an upset / detected an uncorrectable one, with all the
  // faults' memory upsets present at once.
  int64_t ecc_corrected = 0, ecc_detected = 0;
  std::vector<int64_t> changed_images;  // frames whose output codes differ from the fault-free run
  torch::Tensor changed_codes;          // their output codes [n, C, h, w], float32
  int64_t codes_changed = 0;
  bool output_changed() const { return !changed_images.empty(); }
};

class FaultSimulator {
 public:
  // Runs the fault-free design on images [N, 3, H, W] and keeps every value's codes.
  FaultSimulator(const ExportGraph& streamlined, const DesignMemories& memories, const torch::Tensor& images);
  ~FaultSimulator();

  int64_t frames() const { return frames_; }
  const DesignMemories& memories() const { return mem_; }
  const torch::Tensor& golden_output() const { return golden_.at(output_); }  // [N, C, h, w]
  // The output codes of every frame under the faults (the fault-free ones where unchanged).
  torch::Tensor output_codes(const FaultEffect& e) const;

  // Faults' frames outside [0, frames) are clipped; a fault on a space index or bit
  // outside the design is an error naming it.
  FaultEffect run(const std::vector<Fault>& faults, const Protection& protection) const;

  struct Unit;  // one MVAU / VVAU / Thresholding as the simulator evaluates it

 private:
  struct Changes;  // element -> upset code, per memory space and copy
  struct Dirty {
    std::vector<int64_t> images;  // sorted
    torch::Tensor codes;          // [n, ...]
  };
  using DirtyMap = std::map<std::string, Dirty>;

  Changes resolve(const std::vector<const Fault*>& active, const Protection& p, int64_t* corrected,
                  int64_t* detected) const;
  // Frames [a, b), where `active` (resolved into `changes`) are the faults present.
  void simulate_segment(int64_t a, int64_t b, const std::vector<const Fault*>& active, const Changes& changes,
                        const Protection& p, DirtyMap& dirty) const;
  torch::Tensor gather(const DirtyMap& dirty, const std::string& value, const std::vector<int64_t>& images) const;
  // The output channels `channels` of a unit on `in` [n, C, H, W] with one copy's upsets.
  torch::Tensor channel_outputs(const Unit& u, const torch::Tensor& in, const std::vector<int64_t>& channels,
                                const std::map<int64_t, int64_t>* weights,
                                const std::map<int64_t, int64_t>* thresholds) const;
  // Flips the stream codes of `value` that the active faults hit in frames [a, b).
  void apply_stream_faults(const std::string& value, int64_t a, int64_t b, const std::vector<const Fault*>& active,
                           DirtyMap& dirty) const;
  int64_t golden_element(size_t space, int64_t element) const;  // a memory element's fault-free code

  ExportGraph graph_;
  DesignMemories mem_;
  FastIntGraphEngine engine_;
  std::vector<FastIntGraphEngine::StepInfo> steps_;
  std::map<std::string, torch::Tensor> golden_;  // value -> [N, ...] float32 codes, contiguous
  std::vector<std::unique_ptr<Unit>> units_;     // by the MultiThreshold step that ends them
  std::map<size_t, size_t> unit_at_step_;        // MultiThreshold step -> units_ index
  std::map<size_t, size_t> unit_of_space_;       // memory space -> units_ index
  std::map<std::string, std::vector<size_t>> stream_spaces_;  // value -> its activation spaces
  std::string output_;
  int64_t frames_ = 0;
};

}  // namespace sq
