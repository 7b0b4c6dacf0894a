#include "sensitivity/sweep.h"

#include <chrono>
#include <cstdio>
#include <filesystem>
#include <nlohmann/json.hpp>
#include <set>
#include <sstream>

#include "models/layer_table.h"
#include "quant/bitwidth_config.h"
#include "train/checkpoint.h"
#include "util/error.h"
#include "util/fs.h"

namespace fs = std::filesystem;

namespace sq {

std::vector<int> parse_layer_list(const std::string& text, int num_layers) {
  std::vector<int> out;
  std::set<int> seen;
  std::stringstream ss(text);
  std::string part;
  auto number = [&](const std::string& s) {
    size_t pos = 0;
    int v = -1;
    try {
      v = std::stoi(s, &pos);
    } catch (const std::exception&) {
      pos = 0;
    }
    SQ_CHECK(pos == s.size() && v >= 0 && v < num_layers,
             "--layers '" << text << "': '" << s << "' is not a layer index (0.." << num_layers - 1 << ")");
    return v;
  };
  while (std::getline(ss, part, ',')) {
    const auto dash = part.find('-');
    const int lo = number(dash == std::string::npos ? part : part.substr(0, dash));
    const int hi = dash == std::string::npos ? lo : number(part.substr(dash + 1));
    SQ_CHECK(lo <= hi, "--layers '" << text << "': range '" << part << "' is empty");
    for (int i = lo; i <= hi; ++i)
      if (seen.insert(i).second) out.push_back(i);
  }
  SQ_CHECK(!out.empty(), "--layers '" << text << "' selects no layer");
  return out;
}

std::vector<int> shard_layers(const std::vector<int>& layers, int index, int count) {
  std::vector<int> out;
  for (size_t k = index; k < layers.size(); k += count) out.push_back(layers[k]);
  return out;
}

void parse_shard(const std::string& text, int* index, int* count) {
  const auto slash = text.find('/');
  bool ok = slash != std::string::npos;
  try {
    if (ok) {
      *index = std::stoi(text.substr(0, slash));
      *count = std::stoi(text.substr(slash + 1));
    }
  } catch (const std::exception&) {
    ok = false;
  }
  SQ_CHECK(ok && *count >= 1 && *index >= 0 && *index < *count,
           "--shard '" << text << "' is not i/n with 0 <= i < n (e.g. $SLURM_ARRAY_TASK_ID/$SLURM_ARRAY_TASK_COUNT)");
}

namespace {

struct PlannedRun {
  SweepRow row;  // identity fields filled; metrics come from the run
  BitWidthConfig bits;
  std::string dir_name;
};

PlannedRun plan_baseline(const SweepConfig& c, const BitWidthConfig& base) {
  PlannedRun p{SweepRow{}, base, "baseline"};
  p.row.base = c.base;
  return p;
}

PlannedRun plan_layer(const SweepConfig& c, const BitWidthConfig& base, const LayerInfo& l) {
  PlannedRun p{SweepRow{}, base, ""};
  p.row.layer = l.index;
  p.row.name = l.name;
  p.row.role = layer_role_name(l.role);
  p.row.params = l.params;
  p.row.macs = l.macs;
  p.row.probe = c.probe.str();
  p.row.base = c.base;
  LayerBits b = base.layer(l.index);
  (c.probe.kind == Probe::Kind::Weight ? b.weight_bits : b.act_bits) = c.probe.bits;
  p.bits.set_layer(l.index, b);
  p.dir_name = "layer" + std::to_string(l.index) + "_" + (c.probe.kind == Probe::Kind::Weight ? "w" : "a") +
               std::to_string(c.probe.bits);
  return p;
}

SweepRow run_one(const SweepConfig& c, const ModelConfig& model, const PlannedRun& p) {
  const auto t0 = std::chrono::steady_clock::now();
  const std::string configs = join_path(c.out, "configs");
  fs::create_directories(configs);
  const std::string bits_path = join_path(configs, p.dir_name + ".json");
  write_json_atomic(bits_path, p.bits.to_json());

  TrainConfig t = c.train;
  t.out = join_path(join_path(c.out, "runs"), p.dir_name);
  t.init = c.init;
  t.bits = bits_path;
  t.model = model;
  t.force = true;  // a run killed half-way starts over
  t.resume = false;
  t.stop_after = 0;
  const TrainResult res = train(t);
  if (!c.keep_checkpoints)
    for (const char* f : {"last.pt", "best.pt"}) fs::remove(join_path(t.out, f));

  SweepRow r = p.row;
  r.esa_score = res.best.esa_score;
  r.e_q_deg = res.best.e_q_deg;
  r.e_t_m = res.best.e_t_m;
  r.epochs = t.epochs;
  r.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  return r;
}

}  // namespace

SweepSummary run_sweep(const SweepConfig& c) {
  SQ_CHECK(!c.out.empty(), "sensitivity run: --out is required");
  SQ_CHECK(!c.init.empty(), "sensitivity run: --init CKPT (the Float32 model every run starts from) is required");
  const CheckpointMeta init = read_checkpoint_meta(c.init);
  ModelConfig model = init.model;
  if (c.train.model.image_h > 0 && c.train.model.image_w > 0) {
    model.image_h = c.train.model.image_h;
    model.image_w = c.train.model.image_w;
  }
  const LayerTable table = LayerTable::build(model);
  const BitWidthConfig base = BitWidthConfig::load(c.base, table);
  SQ_CHECK(!base.is_float(), "--base '" << c.base << "': the base of a sweep must be quantized (e.g. int8)");
  fs::create_directories(c.out);

  std::vector<int> layers = c.layers;
  if (layers.empty())
    for (const auto& l : table.layers()) layers.push_back(l.index);
  std::vector<PlannedRun> plan;
  if (c.shard_index == 0) plan.push_back(plan_baseline(c, base));
  for (int i : shard_layers(layers, c.shard_index, c.shard_count)) plan.push_back(plan_layer(c, base, table.at(i)));

  SweepSummary s;
  std::set<std::string> done;
  for (const auto& r : read_sweep_results(c.out)) done.insert(r.key());
  int todo = 0;
  for (const auto& p : plan) todo += done.count(p.row.key()) ? 0 : 1;
  std::fprintf(stderr, "sensitivity: shard %d/%d, %zu runs, %d to do, %zu already in %s\n", c.shard_index,
               c.shard_count, plan.size(), todo, plan.size() - todo, results_path(c.out).c_str());
  const auto t0 = std::chrono::steady_clock::now();
  for (const auto& p : plan) {
    if (done.count(p.row.key())) {
      ++s.skipped;
      continue;
    }
    std::fprintf(stderr, "sensitivity: run %d of %d: %s %s\n", s.ran + 1, todo,
                 p.row.is_baseline() ? "baseline" : ("layer " + std::to_string(p.row.layer) + " (" + p.row.name + ")").c_str(),
                 p.row.is_baseline() ? c.base.c_str() : p.row.probe.c_str());
    const SweepRow r = run_one(c, model, p);
    append_sweep_result(c.out, r);
    ++s.ran;
    const double elapsed = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    std::fprintf(stderr, "sensitivity: run %d of %d done: ESA %.4f (%.0f s); ETA %.0f s\n", s.ran, todo, r.esa_score,
                 r.seconds, elapsed / s.ran * (todo - s.ran));
  }
  s.rows = read_sweep_results(c.out);
  return s;
}

}  // namespace sq
