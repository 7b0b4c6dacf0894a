#include "export/dataflow/fifo_sim.h"

#include <algorithm>
#include <cmath>
#include <map>
#include <sstream>

#include "util/error.h"

namespace sq {

namespace {

// Token indices within a frame, raster order.
struct Window {
  const UnitTiming& u;
  // The last input token the window of output j needs.
  int64_t need(int64_t j) const {
    const int64_t oy = j / u.out_w, ox = j % u.out_w;
    const int64_t y = std::min(u.in_h - 1, oy * u.stride - u.pad + u.kernel - 1);
    const int64_t x = std::min(u.in_w - 1, ox * u.stride - u.pad + u.kernel - 1);
    return y * u.in_w + x;
  }
  // The first input token that output j or a later one still needs.
  int64_t first(int64_t j) const {
    const int64_t oy = j / u.out_w, ox = j % u.out_w;
    return std::max<int64_t>(0, oy * u.stride - u.pad) * u.in_w + std::max<int64_t>(0, ox * u.stride - u.pad);
  }
  // A window spans (k-1) rows + k tokens; the generator reads one row further ahead.
  int64_t buffer() const { return u.kernel == 1 && u.stride == 1 ? 1 : u.kernel * u.in_w + u.kernel; }
};

// Most tokens in a FIFO written at `put` and read at `get` (both sorted); a read at the
// same time as a write comes after it.
int64_t max_occupancy(const std::vector<double>& put, const std::vector<double>& get) {
  int64_t best = 0, level = 0;
  size_t i = 0, j = 0;
  while (i < put.size()) {
    if (j < get.size() && get[j] < put[i]) {
      --level;
      ++j;
    } else {
      ++level;
      ++i;
      best = std::max(best, level);
    }
  }
  return best;
}

}  // namespace

UnitTiming unit_timing(const FoldedUnit& fu) {
  const Unit& u = fu.unit;
  const Folding& f = fu.folding;
  UnitTiming t;
  t.name = u.name;
  t.inputs = u.inputs;
  t.in_h = u.ifm_h;
  t.in_w = u.ifm_w;
  t.out_h = u.ofm_h;
  t.out_w = u.ofm_w;
  t.kernel = u.kernel;
  t.stride = u.stride;
  t.pad = u.pad;
  const double out_pixels = static_cast<double>(u.ofm_h * u.ofm_w);
  switch (u.kind) {
    case UnitKind::MVAU:
      t.read = static_cast<double>(u.channels) / static_cast<double>(f.simd);
      t.words_per_token = u.mh() / f.pe;
      break;
    case UnitKind::VVAU:
      t.read = static_cast<double>(u.channels) / static_cast<double>(f.pe);
      t.words_per_token = u.channels / f.pe;
      break;
    default:
      t.read = static_cast<double>(u.channels) / static_cast<double>(f.pe);
      t.words_per_token = u.channels / f.pe;
  }
  t.compute = static_cast<double>(fu.cycles) / out_pixels;
  t.token_bits = u.out_channels * u.output_bits;
  return t;
}

FifoSimulation simulate_fifos(const std::vector<UnitTiming>& units, int frames, double source_period) {
  SQ_CHECK(frames >= 1 && !units.empty(), "FIFO simulation: needs units and at least one frame");
  std::map<std::string, std::vector<double>> produced;  // unit -> output token times, all frames
  std::map<std::string, const UnitTiming*> by_name;
  {
    // The source: input tokens of the first unit's input frame.
    const UnitTiming& first = units.front();
    const int64_t n = first.in_h * first.in_w;
    std::vector<double> src(n * frames);
    for (int64_t i = 0; i < n * frames; ++i) src[i] = source_period * static_cast<double>(i);
    produced["input"] = std::move(src);
  }
  FifoSimulation sim;
  for (const UnitTiming& u : units) {
    by_name[u.name] = &u;
    const Window w{u};
    const int64_t n_in = u.in_h * u.in_w, n_out = u.out_h * u.out_w;
    std::vector<std::vector<double>> reads(u.inputs.size(), std::vector<double>(n_in * frames));
    std::vector<double> out(n_out * frames);
    for (size_t k = 0; k < u.inputs.size(); ++k) {
      const auto it = produced.find(u.inputs[k]);
      SQ_CHECK(it != produced.end(), "FIFO simulation: unit '" << u.name << "' reads '" << u.inputs[k]
                                                               << "', which comes later or not at all");
      SQ_CHECK(static_cast<int64_t>(it->second.size()) == n_in * frames,
               "FIFO simulation: '" << u.inputs[k] << "' makes " << it->second.size() / frames
                                    << " tokens a frame, '" << u.name << "' reads " << n_in);
    }
    // Reads and outputs interleaved in time order: read token i when it has arrived, the
    // port is free and the buffer has room; compute output j when its window is in.
    double port = 0, stage = 0, last_start = 0;
    int64_t i = 0, j = 0;
    const int64_t total_in = n_in * frames, total_out = n_out * frames;
    auto arrival = [&](int64_t t) {
      double a = 0;
      for (size_t k = 0; k < u.inputs.size(); ++k) a = std::max(a, produced[u.inputs[k]][t]);
      return a;
    };
    auto released = [&](int64_t out) { return out / n_out * n_in + w.first(out % n_out); };
    while (j < total_out) {
      const int64_t need = j / n_out * n_in + w.need(j % n_out);
      const bool can_read = i < total_in && i - released(j) < w.buffer();
      if (i <= need) {
        SQ_CHECK(can_read, "FIFO simulation: the window of '" << u.name << "' does not fit its buffer");
      }
      // Room for token i opened when output j-1 started, unless there was room before.
      const bool room_before = j == 0 || i - released(j - 1) < w.buffer();
      const double read_at = can_read ? std::max({arrival(i), port, room_before ? 0.0 : last_start}) : INFINITY;
      const double compute_at = i > need ? std::max(stage, reads[0][need] + u.read) : INFINITY;
      if (read_at <= compute_at) {
        for (auto& r : reads) r[i] = read_at;
        port = read_at + u.read;
        ++i;
      } else {
        last_start = compute_at;
        stage = compute_at + u.compute;
        out[j] = stage;
        ++j;
      }
    }
    // FIFOs into this unit: its producers' tokens against its reads.
    for (size_t k = 0; k < u.inputs.size(); ++k) {
      if (u.inputs[k] == "input") continue;
      const UnitTiming& from = *by_name.at(u.inputs[k]);
      FifoDepth d;
      d.from = u.inputs[k];
      d.to = u.name;
      d.input = static_cast<int>(k);
      d.depth_tokens = std::max<int64_t>(2, max_occupancy(produced[u.inputs[k]], reads[k]));
      d.depth_words = std::max<int64_t>(2, d.depth_tokens * from.words_per_token);
      d.bits = d.depth_tokens * from.token_bits;
      d.width_bits = from.token_bits / std::max<int64_t>(1, from.words_per_token);
      sim.total_bits += d.bits;
      sim.fifos.push_back(d);
    }
    produced[u.name] = std::move(out);
  }
  const auto& last = produced[units.back().name];
  const int64_t per_frame = static_cast<int64_t>(last.size()) / frames;
  sim.frame_interval = frames > 1 ? static_cast<int64_t>(last.back() - last[last.size() - 1 - per_frame]) : 0;
  return sim;
}

FifoSimulation simulate_fifos(const FoldingPlan& plan, int frames) {
  std::vector<UnitTiming> units;
  for (const FoldedUnit& fu : plan.units) units.push_back(unit_timing(fu));
  SQ_CHECK(!units.empty(), "FIFO simulation: the plan has no units");
  const double n_in = static_cast<double>(units.front().in_h * units.front().in_w);
  return simulate_fifos(units, frames, static_cast<double>(plan.cycles_per_frame) / n_in);
}

Resources fifo_resources(const FifoSimulation& sim) {
  Resources r;
  for (const FifoDepth& f : sim.fifos) r += fifo_cost(f.width_bits, f.depth_words);
  return r;
}

std::string fifo_report(const FifoSimulation& sim) {
  std::vector<FifoDepth> deepest = sim.fifos;
  std::sort(deepest.begin(), deepest.end(), [](const FifoDepth& a, const FifoDepth& b) { return a.bits > b.bits; });
  const Resources r = fifo_resources(sim);
  std::ostringstream out;
  out << "FIFOs: " << sim.fifos.size() << ", " << sim.total_bits << " bits in all (~" << r.bram18 << " BRAM18, "
      << r.lut << " LUT); simulated frame interval " << sim.frame_interval << " cycles\n"
      << "| FIFO | depth (words) | width (bits) | bits |\n|---|---|---|---|\n";
  for (size_t i = 0; i < deepest.size() && i < 8; ++i)
    out << "| " << deepest[i].from << " -> " << deepest[i].to << " | " << deepest[i].depth_words << " | "
        << deepest[i].width_bits << " | " << deepest[i].bits << " |\n";
  return out.str();
}

}  // namespace sq
