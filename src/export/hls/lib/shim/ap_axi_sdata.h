// Minimal ap_axiu for C simulation with g++ (Vitis HLS has the real ap_axi_sdata.h):
// one AXI4-Stream beat, TDATA of D bits with TKEEP / TSTRB per byte and TLAST. The
// generated design uses no TUSER, TID or TDEST (ap_axiu<D, 0, 0, 0>); they are kept
// one bit wide here so that the members exist.
#pragma once

#include <ap_int.h>

template <int D, int U, int TI, int TD>
struct ap_axiu {
  ap_uint<D> data;
  ap_uint<(D + 7) / 8> keep;
  ap_uint<(D + 7) / 8> strb;
  ap_uint<(U > 0 ? U : 1)> user;
  ap_uint<1> last;
  ap_uint<(TI > 0 ? TI : 1)> id;
  ap_uint<(TD > 0 ? TD : 1)> dest;
};
