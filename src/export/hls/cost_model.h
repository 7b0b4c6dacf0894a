// FPGA resource estimates of the dataflow units, with FINN's analytical formulas
// (FINN-R, Blott et al. 2018, as FINN's MVAU / VVAU implement them):
//   LUT  = 300 + 1.1 P (mult + addertree + acc + thr + comp) + c2, with
//          mult      = Q (2 ceil((W+A)/6) - 1)(W+A)   (0 when multiplying in DSPs)
//          addertree = (W+A)(2Q - 1)                  (MVAU; none in the VVAU)
//          acc       = accumulator bits (the exact accumulator datatype)
//          thr       = (2^B - 1) acc ceil(TMEM/64),  comp = (2^B - 1) acc,  TMEM = MH/P
//          c2        = P Q W ceil(WMEM/64) when the weights sit in LUTRAM
//   BRAM18 by the weight memory's width P Q W and depth WMEM = MW MH/(P Q) (UG573's
//          RAMB18 aspect ratios); weights of depth <= 128 go to LUTRAM instead;
//   DSP  = P Q ceil((W+A)/48) (MVAU), P ceil((W+A)/48) (VVAU) when multiplying in DSPs.
// The sliding-window line buffer is priced by the same memory table (width SIMD A, depth
// k IFM_W C / SIMD); Thresholding units by the MVAU's threshold terms; AddStreams and
// DuplicateStreams by a small per-PE adder / register estimate of our own.
#pragma once

#include <cstdint>
#include <string>

#include "export/hls/units.h"

namespace sq {

struct Resources {
  double lut = 0, bram18 = 0, dsp = 0;
  Resources& operator+=(const Resources& o) {
    lut += o.lut;
    bram18 += o.bram18;
    dsp += o.dsp;
    return *this;
  }
};

struct Board {
  std::string name;
  Resources capacity;
};
// "zcu104" (230,400 LUT, 624 BRAM18, 1,728 DSP) or "ultra96" (70,560, 432, 360);
// errors list the allowed names.
Board board_by_name(const std::string& name);

// How a unit is folded: PE output channels and SIMD input elements per cycle.
struct Folding {
  int64_t pe = 1, simd = 1;
  bool dsp = false;        // resType: multiply in DSPs instead of LUTs
  bool block_ram = false;  // ram_style of the weights: block RAM or LUTRAM (distributed)
};

// RAMB18s for a memory of `width` bits x `depth` words (FINN's table).
int64_t bram18_for(int64_t width, int64_t depth);

// Weight memory depth WMEM (0 without weights) and threshold memory depth TMEM.
int64_t weight_mem_depth(const Unit& u, const Folding& f);
int64_t threshold_mem_depth(const Unit& u, const Folding& f);

Resources unit_resources(const Unit& u, const Folding& f);

}  // namespace sq
