// Verilator test bench of the generated top (spacequant rtlsim builds and runs it):
//   rtlsim INPUT.bin OUTPUT.bin REPORT.json [BACKPRESSURE BUBBLES SEED STALL_LIMIT DEPTHS]
// INPUT.bin: N frames of input codes, int32 little-endian, [N][C][H][W]; they stream in
// back to back as NHWC AXI4-Stream beats. OUTPUT.bin: the output codes, [N][C][h][w].
// BACKPRESSURE: the probability that m_axis_tready is low in a clock; BUBBLES: that a
// new input beat is held back a clock (a beat once valid stays valid until taken, as
// AXI4-Stream requires). REPORT.json: cycles, each frame's first input and last output
// clock, every FIFO's highest occupancy, every block's stall counts, TLAST errors, and
// a deadlock (no handshake and no FIFO change for STALL_LIMIT clocks) with the FIFOs'
// occupancy and the blocks' stall state at that point. Exit status 0, 2 (bad input),
// 4 (deadlock). DEPTHS: a text file of every FIFO's depth in the top's order (the
// simulation build holds a frame in each; default: the exported depths are not known
// here, so a run without it takes every FIFO at its capacity).
#include <algorithm>
#include <chrono>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <random>
#include <string>
#include <vector>

#include "Vspacequant_top.h"
#include "tb_config.h"
#include "verilated.h"

namespace {

// Port access for every width Verilator uses: integers up to 64 bits, VlWide beyond.
template <class T>
void set_word(T& port, const std::vector<uint32_t>& w) {
  uint64_t v = w.empty() ? 0 : w[0];
  if (w.size() > 1) v |= uint64_t(w[1]) << 32;
  port = static_cast<T>(v);
}
template <std::size_t N>
void set_word(VlWide<N>& port, const std::vector<uint32_t>& w) {
  for (std::size_t i = 0; i < N; ++i) port[i] = i < w.size() ? w[i] : 0;
}
template <class T>
uint64_t get_bits(const T& port, unsigned lo, unsigned n) {
  const uint64_t v = static_cast<uint64_t>(port) >> lo;
  return n >= 64 ? v : v & ((uint64_t(1) << n) - 1);
}
// Up to 64 bits from 32-bit words, a word's worth at a time.
template <class Words>
uint64_t bits_of(const Words& w, unsigned lo, unsigned n) {
  uint64_t v = 0;
  for (unsigned done = 0; done < n;) {
    const unsigned bit = lo + done, off = bit % 32, take = std::min(32 - off, n - done);
    const uint64_t mask = take == 32 ? 0xffffffffull : (uint64_t(1) << take) - 1;
    v |= ((uint64_t(w[bit / 32]) >> off) & mask) << done;
    done += take;
  }
  return v;
}
template <std::size_t N>
uint64_t get_bits(const VlWide<N>& port, unsigned lo, unsigned n) {
  return bits_of(port, lo, n);
}

// Element e (BITS wide) of a packed word, signed or not.
int64_t element(const std::vector<uint32_t>& w, unsigned e, unsigned bits, bool is_signed) {
  uint64_t v = bits_of(w, e * bits, bits);
  if (is_signed && bits < 64 && ((v >> (bits - 1)) & 1)) v |= ~uint64_t(0) << bits;
  return static_cast<int64_t>(v);
}

template <class T>
std::vector<uint32_t> read_word(const T& port, unsigned bits) {
  std::vector<uint32_t> w((bits + 31) / 32, 0);
  for (unsigned i = 0; i < w.size(); ++i) w[i] = static_cast<uint32_t>(get_bits(port, 32 * i, bits - 32 * i < 32 ? bits - 32 * i : 32));
  return w;
}

[[noreturn]] void fail(const std::string& what) {
  std::fprintf(stderr, "rtlsim: %s\n", what.c_str());
  std::exit(2);
}

}  // namespace

int main(int argc, char** argv) {
  if (argc != 4 && argc != 9)
    fail("usage: rtlsim INPUT.bin OUTPUT.bin REPORT.json [BACKPRESSURE BUBBLES SEED STALL_LIMIT DEPTHS]");
  const bool full = argc == 9;
  const double backpressure = full ? std::atof(argv[4]) : 0.0, bubbles = full ? std::atof(argv[5]) : 0.0;
  const unsigned seed = full ? static_cast<unsigned>(std::atol(argv[6])) : 1u;
  const uint64_t stall_limit = full ? std::strtoull(argv[7], nullptr, 10) : 1000000ull;
  std::vector<uint32_t> limits((SQ_FIFOS * SQ_COUNT_BITS + 31) / 32 + 1, 0);
  for (unsigned i = 0; i < SQ_FIFOS; ++i) {
    unsigned long long d = (1ull << SQ_COUNT_BITS) - 1;
    if (full) {
      static FILE* depths = std::fopen(argv[8], "r");
      if (!depths || std::fscanf(depths, "%llu", &d) != 1) fail(std::string("'") + argv[8] + "' lists fewer FIFO depths than the design's");
    }
    for (unsigned b = 0; b < SQ_COUNT_BITS; ++b)
      if ((d >> b) & 1) limits[(i * SQ_COUNT_BITS + b) / 32] |= 1u << ((i * SQ_COUNT_BITS + b) % 32);
  }
  constexpr size_t in_size = size_t(SQ_IN_C) * SQ_IN_H * SQ_IN_W, out_size = size_t(SQ_OUT_C) * SQ_OUT_H * SQ_OUT_W;
  FILE* f = std::fopen(argv[1], "rb");
  if (!f) fail(std::string("cannot read '") + argv[1] + "'");
  std::vector<int32_t> input;
  for (int32_t v; std::fread(&v, sizeof v, 1, f) == 1;) input.push_back(v);
  std::fclose(f);
  if (input.empty() || input.size() % in_size) fail(std::string("'") + argv[1] + "' is not a whole number of input frames");
  const size_t frames = input.size() / in_size;

  // The input beats, NHWC, SQ_IN_ELEMS channels a beat.
  constexpr unsigned in_words_per_frame = SQ_IN_H * SQ_IN_W * (SQ_IN_C / SQ_IN_ELEMS);
  std::vector<std::vector<uint32_t>> beats;
  beats.reserve(frames * in_words_per_frame);
  for (size_t n = 0; n < frames; ++n)
    for (unsigned p = 0; p < SQ_IN_H * SQ_IN_W; ++p)
      for (unsigned c0 = 0; c0 < SQ_IN_C; c0 += SQ_IN_ELEMS) {
        std::vector<uint32_t> w((SQ_IN_AXIS_BITS + 31) / 32, 0);
        for (unsigned e = 0; e < SQ_IN_ELEMS; ++e) {
          const uint64_t v = static_cast<uint64_t>(input[n * in_size + (c0 + e) * SQ_IN_H * SQ_IN_W + p]);
          for (unsigned b = 0; b < SQ_IN_BITS; ++b) {
            const unsigned bit = e * SQ_IN_BITS + b;
            if ((v >> b) & 1) w[bit / 32] |= 1u << (bit % 32);
          }
        }
        beats.push_back(w);
      }

  Verilated::commandArgs(1, argv);
  Vspacequant_top top;
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> coin(0.0, 1.0);
  top.ap_clk = 0;
  top.ap_rst_n = 0;
  top.s_axis_tvalid = 0;
  top.m_axis_tready = 0;
  set_word(top.monitor_fifo_limits, limits);
  for (int i = 0; i < 4; ++i) {
    top.ap_clk = 0; top.eval();
    top.ap_clk = 1; top.eval();
  }
  top.ap_rst_n = 1;

  std::vector<int32_t> output(frames * out_size);
  std::vector<uint64_t> fifo_max(SQ_FIFOS, 0), fifo_now(SQ_FIFOS, 0), stall_in(SQ_BLOCKS, 0), stall_out(SQ_BLOCKS, 0);
  std::vector<int> stall_in_now(SQ_BLOCKS, 0), stall_out_now(SQ_BLOCKS, 0);
  std::vector<uint64_t> stall_in_mark(SQ_BLOCKS, 0), stall_out_mark(SQ_BLOCKS, 0);
  std::vector<uint64_t> stall_in_frame(SQ_BLOCKS, 0), stall_out_frame(SQ_BLOCKS, 0);
  std::vector<uint64_t> first_input(frames, 0), last_output(frames, 0);
  constexpr unsigned out_words_per_frame = SQ_OUT_H * SQ_OUT_W * (SQ_OUT_C / SQ_OUT_ELEMS);
  size_t in_beat = 0, out_beat = 0;
  uint64_t cycle = 0, last_progress = 0, tlast_errors = 0;
  bool holding = false, deadlock = false;
  const auto t0 = std::chrono::steady_clock::now();
  while (out_beat < frames * out_words_per_frame) {
    // Inputs change while the clock is low.
    const bool offer = in_beat < beats.size() && (holding || coin(rng) >= bubbles);
    top.s_axis_tvalid = offer;
    if (offer) set_word(top.s_axis_tdata, beats[in_beat]);
    top.m_axis_tready = coin(rng) >= backpressure;
    top.ap_clk = 0;
    top.eval();
    bool progress = false;
    if (offer && top.s_axis_tready) {
      if (in_beat % in_words_per_frame == 0) first_input[in_beat / in_words_per_frame] = cycle;
      ++in_beat;
      holding = false;
      progress = true;
    } else {
      holding = offer;
    }
    if (top.m_axis_tvalid && top.m_axis_tready) {
      const std::vector<uint32_t> w = read_word(top.m_axis_tdata, SQ_OUT_AXIS_BITS);
      const size_t n = out_beat / out_words_per_frame, k = out_beat % out_words_per_frame;
      const unsigned p = static_cast<unsigned>(k / (SQ_OUT_C / SQ_OUT_ELEMS));
      const unsigned c0 = static_cast<unsigned>(k % (SQ_OUT_C / SQ_OUT_ELEMS)) * SQ_OUT_ELEMS;
      for (unsigned e = 0; e < SQ_OUT_ELEMS; ++e)
        output[n * out_size + (c0 + e) * SQ_OUT_H * SQ_OUT_W + p] =
            static_cast<int32_t>(element(w, e, SQ_OUT_BITS, SQ_OUT_SIGNED));
      const bool last = k + 1 == out_words_per_frame;
      if (bool(top.m_axis_tlast) != last) ++tlast_errors;
      if (last) {
        last_output[n] = cycle;
        // The stalls of the last frame interval: between the last two frames' ends.
        stall_in_frame = stall_in, stall_out_frame = stall_out;
        for (unsigned i = 0; i < SQ_BLOCKS; ++i) stall_in_frame[i] -= stall_in_mark[i], stall_out_frame[i] -= stall_out_mark[i];
        stall_in_mark = stall_in, stall_out_mark = stall_out;
      }
      ++out_beat;
      progress = true;
    }
    for (unsigned i = 0; i < SQ_FIFOS; ++i) {
      const uint64_t c = get_bits(top.monitor_fifo_counts, i * SQ_COUNT_BITS, SQ_COUNT_BITS);
      if (c != fifo_now[i]) progress = true;
      fifo_now[i] = c;
      if (c > fifo_max[i]) fifo_max[i] = c;
    }
    for (unsigned i = 0; i < SQ_BLOCKS; ++i) {
      stall_in_now[i] = static_cast<int>(get_bits(top.monitor_stalls, 2 * i, 1));
      stall_out_now[i] = static_cast<int>(get_bits(top.monitor_stalls, 2 * i + 1, 1));
      stall_in[i] += stall_in_now[i];
      stall_out[i] += stall_out_now[i];
    }
    top.ap_clk = 1;
    top.eval();
    if (progress) last_progress = cycle;
    ++cycle;
    if (cycle - last_progress > stall_limit) {
      deadlock = true;
      break;
    }
  }
  const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  top.final();

  f = std::fopen(argv[2], "wb");
  if (!f || std::fwrite(output.data(), sizeof(int32_t), output.size(), f) != output.size())
    fail(std::string("cannot write '") + argv[2] + "'");
  std::fclose(f);
  f = std::fopen(argv[3], "w");
  if (!f) fail(std::string("cannot write '") + argv[3] + "'");
  auto list = [&](const char* key, const auto& v, bool comma) {
    std::fprintf(f, "  \"%s\": [", key);
    for (size_t i = 0; i < v.size(); ++i) std::fprintf(f, "%s%llu", i ? ", " : "", (unsigned long long)v[i]);
    std::fprintf(f, "]%s\n", comma ? "," : "");
  };
  std::fprintf(f, "{\n  \"frames\": %zu,\n  \"cycles\": %llu,\n  \"seconds\": %.3f,\n  \"input_beats\": %zu,\n"
               "  \"output_beats\": %zu,\n  \"tlast_errors\": %llu,\n  \"deadlock\": %s,\n  \"stalled_for\": %llu,\n",
               frames, (unsigned long long)cycle, seconds, in_beat, out_beat, (unsigned long long)tlast_errors,
               deadlock ? "true" : "false", (unsigned long long)(cycle - 1 - last_progress));
  list("first_input_cycle", first_input, true);
  list("last_output_cycle", last_output, true);
  list("fifo_max", fifo_max, true);
  list("fifo_now", fifo_now, true);
  list("stall_in", stall_in, true);
  list("stall_out", stall_out, true);
  list("stall_in_last_frame", stall_in_frame, true);
  list("stall_out_last_frame", stall_out_frame, true);
  list("stall_in_now", stall_in_now, true);
  list("stall_out_now", stall_out_now, false);
  std::fprintf(f, "}\n");
  std::fclose(f);
  return deadlock ? 4 : 0;
}
