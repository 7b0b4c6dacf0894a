// FIFO sizing by simulation: a token-level timing model of the folded pipeline (one
// token = one pixel of a stream, all its channels), run over several frames with
// unbounded FIFOs; each FIFO's depth is the most tokens it ever held (at least 2).
// Each unit is a server with
//   - an input port reading one token per `read` cycles (C / SIMD: the stream's words),
//     into a buffer of `buffer` tokens (the sliding window's k-1 rows + k pixels; 1 for
//     pixel-wise units), released as the window moves on;
//   - a compute stage producing output token j in `compute` cycles (its folded cycles
//     per output pixel), once the last input token its window needs has been read;
//   - AddStreams reads token j of both inputs together; DuplicateStreams writes each
//     token to both outputs.
// The residual branches come out on their own: the shortcut FIFO of a block must hold
// the tokens that the block's three convolutions are still working on.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "export/dataflow/folding.h"

namespace sq {

// One unit's timing (derived from its folding by unit_timing, or set by hand in tests).
struct UnitTiming {
  std::string name;
  std::vector<std::string> inputs;  // producers, "input" for the pixel source
  int64_t in_h = 1, in_w = 1, out_h = 1, out_w = 1;
  int64_t kernel = 1, stride = 1, pad = 0;
  double read = 1;     // cycles per input token
  double compute = 1;  // cycles per output token
  int64_t token_bits = 0;  // bits of one output token (C x datatype bits)
  int64_t words_per_token = 1;  // output stream words per token (C / PE)
};
UnitTiming unit_timing(const FoldedUnit& fu);

struct FifoDepth {
  std::string from, to;
  int input = 0;             // which input of `to` it feeds
  int64_t depth_tokens = 2;  // most tokens held, at least 2
  int64_t depth_words = 2;   // in stream words (FINN's FIFO depth)
  int64_t width_bits = 0;    // one stream word
  int64_t bits = 0;          // depth_tokens x token bits
};

struct FifoSimulation {
  std::vector<FifoDepth> fifos;  // one per edge between units (not from the source)
  int64_t total_bits = 0;
  int64_t frame_interval = 0;    // cycles between the last two frames' last outputs
};

// `source_period`: cycles between input tokens (0: all at once; < 0: the plan's
// cycles per frame spread over the input frame).
FifoSimulation simulate_fifos(const std::vector<UnitTiming>& units, int frames, double source_period);
FifoSimulation simulate_fifos(const FoldingPlan& plan, int frames = 3);

// The FIFOs' memory (block RAM when deeper than 128 words, else LUTRAM) and the report.
Resources fifo_resources(const FifoSimulation& sim);
std::string fifo_report(const FifoSimulation& sim);

}  // namespace sq
