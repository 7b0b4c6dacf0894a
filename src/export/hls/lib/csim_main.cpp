// C-simulation driver of the generated pipeline:
//   csim INPUT.bin OUTPUT.bin CYCLES.json
// INPUT.bin: N images of input codes, int32 little-endian, [N][C][H][W] (the integer
// engine's layout); OUTPUT.bin: the pipeline's output codes, int32, [N][C][h][w];
// CYCLES.json: each unit's clocks per frame (its pipelined loop's iterations).
// Each image goes in as an NHWC stream of AXI4-Stream beats, the top function runs, and
// every stream must be empty afterwards; TLAST must mark exactly the frame's last beat.
#include <cstdio>
#include <cstdlib>
#include <vector>

#include "sq_hls/cycles.h"
#include "sq_hls/packing.h"
#include "top.h"

namespace {

[[noreturn]] void fail(const char* what, const char* path) {
  std::fprintf(stderr, "csim: %s '%s'\n", what, path);
  std::exit(2);
}

}  // namespace

int main(int argc, char** argv) {
  if (argc != 4) {
    std::fprintf(stderr, "usage: csim INPUT.bin OUTPUT.bin CYCLES.json\n");
    return 2;
  }
  constexpr size_t in_size = size_t(SQ_IN_C) * SQ_IN_H * SQ_IN_W, out_size = size_t(SQ_OUT_C) * SQ_OUT_H * SQ_OUT_W;
  FILE* f = std::fopen(argv[1], "rb");
  if (!f) fail("cannot read", argv[1]);
  std::vector<int32_t> input;
  for (int32_t v; std::fread(&v, sizeof v, 1, f) == 1;) input.push_back(v);
  std::fclose(f);
  if (input.empty() || input.size() % in_size) fail("is not a whole number of input images", argv[1]);
  const size_t frames = input.size() / in_size;

  std::vector<int32_t> output(frames * out_size);
  for (size_t n = 0; n < frames; ++n) {
    hls::stream<sq_axis_in> in("input");
    hls::stream<sq_axis_out> out("output");
    const int32_t* x = input.data() + n * in_size;
    for (unsigned p = 0; p < SQ_IN_H * SQ_IN_W; ++p) {
      for (unsigned c0 = 0; c0 < SQ_IN_C; c0 += SQ_IN_ELEMS) {
        sq_axis_in beat;
        beat.data = 0;
        for (unsigned e = 0; e < SQ_IN_ELEMS; ++e)
          sqhls::set_element<SQ_IN_BITS>(beat.data, e, x[(c0 + e) * SQ_IN_H * SQ_IN_W + p]);
        beat.keep = -1;
        beat.strb = -1;
        beat.last = p + 1 == SQ_IN_H * SQ_IN_W && c0 + SQ_IN_ELEMS >= SQ_IN_C;
        in.write(beat);
      }
    }
    spacequant_top(in, out);
    int32_t* y = output.data() + n * out_size;
    for (unsigned p = 0; p < SQ_OUT_H * SQ_OUT_W; ++p) {
      for (unsigned c0 = 0; c0 < SQ_OUT_C; c0 += SQ_OUT_ELEMS) {
        if (out.empty()) {
          std::fprintf(stderr, "csim: frame %zu: the pipeline wrote %u of %zu output words\n", n,
                       p * (SQ_OUT_C / SQ_OUT_ELEMS) + c0 / SQ_OUT_ELEMS, out_size / SQ_OUT_ELEMS);
          return 3;
        }
        const sq_axis_out beat = out.read();
        const bool last = p + 1 == SQ_OUT_H * SQ_OUT_W && c0 + SQ_OUT_ELEMS >= SQ_OUT_C;
        if ((beat.last == ap_uint<1>(1)) != last) {
          std::fprintf(stderr, "csim: frame %zu: output word %u has TLAST %d\n", n,
                       p * (SQ_OUT_C / SQ_OUT_ELEMS) + c0 / SQ_OUT_ELEMS, last ? 0 : 1);
          return 3;
        }
        for (unsigned e = 0; e < SQ_OUT_ELEMS; ++e)
          y[(c0 + e) * SQ_OUT_H * SQ_OUT_W + p] = int32_t(sqhls::element<SQ_OUT_BITS, SQ_OUT_SIGNED>(beat.data, e));
      }
    }
    if (!in.empty() || !out.empty()) {
      std::fprintf(stderr, "csim: frame %zu: %zu input words unread, %zu output words extra\n", n, in.size(), out.size());
      return 3;
    }
  }

  f = std::fopen(argv[2], "wb");
  if (!f || std::fwrite(output.data(), sizeof(int32_t), output.size(), f) != output.size()) fail("cannot write", argv[2]);
  std::fclose(f);
  f = std::fopen(argv[3], "w");
  if (!f) fail("cannot write", argv[3]);
  std::fprintf(f, "{\"frames\": %zu, \"cycles_per_frame\": {", frames);
  bool first = true;
  for (const auto& unit : sqhls::cycle_log()) {  // C++14: no structured bindings
    std::fprintf(f, "%s\n  \"%s\": %llu", first ? "" : ",", unit.first.c_str(),
                 (unsigned long long)(unit.second / frames));
    first = false;
  }
  std::fprintf(f, "\n}}\n");
  std::fclose(f);
  return 0;
}
