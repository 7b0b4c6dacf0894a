#include "sensitivity/sweep.h"

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <nlohmann/json.hpp>
#include <set>
#include <sstream>

#include "models/layer_table.h"
#include "quant/bitwidth_config.h"
#include "train/checkpoint.h"
#include "train/distributed.h"
#include "train/divergence.h"
#include "util/shard_registry.h"
#include "util/cpus.h"
#include "util/error.h"
#include "util/fs.h"

namespace fs = std::filesystem;

namespace sq {

std::vector<int> representative_layers(const LayerTable& table) {
  const auto& all = table.layers();
  const int blocks = all.back().block - 1;  // inverted residuals 1..blocks
  std::vector<int> out{all.front().index};
  for (const auto& l : all)
    if (l.block == 1) out.push_back(l.index);
  for (const int b : {3, (blocks + 1) / 2, blocks})
    for (const auto& l : all)
      if (l.block == std::min(b, blocks) && std::find(out.begin(), out.end(), l.index) == out.end()) out.push_back(l.index);
  out.push_back(all.back().index);
  std::sort(out.begin(), out.end());
  return out;
}

std::vector<int> parse_layer_list(const std::string& text, int num_layers) {
  if (text == "roles") return representative_layers(LayerTable::build(ModelConfig{}));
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
             "--layers '" << text << "': '" << s << "' is not a layer index (0.." << num_layers - 1 << ") or 'roles'");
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

std::vector<Probe> parse_probe_list(const std::string& text) {
  std::vector<Probe> out;
  std::stringstream ss(text);
  std::string part, kind;
  while (std::getline(ss, part, ',')) {
    const bool bare = !part.empty() && part.find(':') == std::string::npos;
    SQ_CHECK(!bare || !kind.empty(), "--probe '" << text << "': '" << part << "' has no kind before it (weight:B or act:B)");
    const Probe p = Probe::parse(bare ? kind + ":" + part : part);
    kind = p.kind == Probe::Kind::Weight ? "weight" : "act";
    for (const Probe& q : out)
      SQ_CHECK(q.str() != p.str(), "--probe '" << text << "' names " << p.str() << " twice");
    out.push_back(p);
  }
  SQ_CHECK(!out.empty(), "--probe '" << text << "' names no probe");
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

const char* method_name(const SweepConfig& c) { return sweep_method_name(c.method); }

// Run directories of the paper's method keep their names; the others get a suffix.
std::string dir_suffix(const SweepConfig& c) { return c.method == SweepMethod::Qat ? "" : std::string("_") + method_name(c); }

PlannedRun plan_baseline(const SweepConfig& c, const BitWidthConfig& base, int repeat) {
  PlannedRun p{SweepRow{}, base, repeat == 0 ? "baseline" : "baseline_repeat" + std::to_string(repeat)};
  p.dir_name += dir_suffix(c);
  p.row.base = c.base;
  p.row.method = method_name(c);
  p.row.repeat = repeat;
  return p;
}

PlannedRun plan_layer(const SweepConfig& c, const BitWidthConfig& base, const LayerInfo& l, const Probe& probe) {
  PlannedRun p{SweepRow{}, base, ""};
  p.row.layer = l.index;
  p.row.name = l.name;
  p.row.role = layer_role_name(l.role);
  p.row.params = l.params;
  p.row.macs = l.macs;
  p.row.probe = probe.str();
  p.row.base = c.base;
  p.row.method = method_name(c);
  p.row.repeat = c.repeat;
  LayerBits b = base.layer(l.index);
  (probe.kind == Probe::Kind::Weight ? b.weight_bits : b.act_bits) = probe.bits;
  p.bits.set_layer(l.index, b);
  p.dir_name = "layer" + std::to_string(l.index) + "_" + (probe.kind == Probe::Kind::Weight ? "w" : "a") +
               std::to_string(probe.bits) + dir_suffix(c) + (c.repeat > 0 ? "_r" + std::to_string(c.repeat) : "");
  return p;
}

SweepRow run_one(const SweepConfig& c, const ModelConfig& model, const PlannedRun& p, int cpu_sharers) {
  const auto t0 = std::chrono::steady_clock::now();
  const std::string configs = join_path(c.out, "configs");
  fs::create_directories(configs);
  const std::string bits_path = join_path(configs, p.dir_name + ".json");
  // Data parallel: rank 0 writes, every rank trains (train() runs the job's ranks).
  Distributed& dist = Distributed::instance({c.train.dist_backend, c.train.dist_timeout}, c.train.device);
  if (dist.rank() == 0) write_json_atomic(bits_path, p.bits.to_json());
  dist.barrier("sweep run config");

  TrainConfig t = c.train;
  t.cpu_sharers = cpu_sharers;
  t.out = join_path(join_path(c.out, "runs"), p.dir_name);
  t.init = c.init;
  t.bits = bits_path;
  t.model = model;
  t.force = true;  // a run killed half-way starts over
  t.resume = false;
  t.stop_after = 0;
  t.split_seed = c.train.split_seed ? c.train.split_seed : c.train.seed;  // one split for all runs
  t.seed = c.train.seed + p.row.repeat;
  const TrainResult res = train(t);
  if (!c.keep_checkpoints && dist.rank() == 0)
    for (const char* f : {"last.pt", "best.pt"}) fs::remove(join_path(t.out, f));

  SweepRow r = p.row;
  r.esa_score = res.best.esa_score;
  r.e_q_deg = res.best.e_q_deg;
  r.e_t_m = res.best.e_t_m;
  r.epochs = t.epochs;
  r.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  return r;
}

EstimatorConfig estimator_config(const SweepConfig& c, const ModelConfig& model) {
  EstimatorConfig e;
  e.data = c.train.data;
  e.init = c.init;
  e.model = model;
  e.split_seed = c.train.split_seed ? c.train.split_seed : c.train.seed;
  e.batch = c.train.batch;
  e.ptq_images = c.ptq_images;
  e.calib_steps = c.train.calib_steps;
  e.hessian_samples = c.hessian_samples;
  e.workers = c.train.workers;
  e.device = c.train.device;
  return e;
}

}  // namespace

SweepSummary run_sweep(const SweepConfig& c) {
  SQ_CHECK(!c.out.empty(), "sensitivity run: --out is required");
  SQ_CHECK(!c.init.empty(), "sensitivity run: --init CKPT (the Float32 model every run starts from) is required");
  SQ_CHECK(c.baseline_repeats >= 1, "--baseline-repeats " << c.baseline_repeats << ": at least 1");
  SQ_CHECK(c.repeat >= 0, "--repeat " << c.repeat << ": 0 or more");
  SQ_CHECK(c.method != SweepMethod::Ptq || c.ptq_images >= 1,
           "--ptq-images " << c.ptq_images << ": at least 1 (without re-estimation: --method ptq-raw)");
  SQ_CHECK(!c.probes.empty(), "sensitivity run: no --probe");
  const bool hessian = predicts_loss(c.method);
  SQ_CHECK(!hessian || (c.probes.size() == 1 && c.probes[0].kind == Probe::Kind::Weight),
           "--method " << method_name(c) << " measures weights and predicts every bit width in one pass: one weight:B "
                       "--probe (the bits it ranks by); act probes need qat or ptq");
  const CheckpointMeta init = read_checkpoint_meta(c.init);
  ModelConfig model = init.model;
  if (c.train.model.image_h > 0 && c.train.model.image_w > 0) {
    model.image_h = c.train.model.image_h;
    model.image_w = c.train.model.image_w;
  }
  const LayerTable table = LayerTable::build(model);
  const BitWidthConfig base = BitWidthConfig::load(c.base, table);
  SQ_CHECK(!base.is_float(), "--base '" << c.base << "': the base of a sweep must be quantized (e.g. int8)");
  // Under torchrun / srun the QAT runs are data parallel over the job's ranks and rank 0
  // writes the rows; the evaluation-only methods run on rank 0 alone.
  Distributed& dist = Distributed::instance({c.train.dist_backend, c.train.dist_timeout}, c.train.device);
  const bool writer = dist.rank() == 0;
  if (c.method != SweepMethod::Qat && !writer) {
    std::fprintf(stderr, "sensitivity (%s): rank %d has nothing to do (this method runs on rank 0)\n",
                 method_name(c), dist.rank());
    return SweepSummary{};
  }
  if (writer) fs::create_directories(c.out);
  // Shards started together on one node divide its CPUs (rank 0 of each registers).
  std::unique_ptr<ShardRegistry> share;
  if (writer) share = std::make_unique<ShardRegistry>(join_path(c.out, ".cpu-share"));
  const auto take_share = [&] {
    const int n = share ? share->sharers() : 1;
    const ThreadChoice t = set_threads(c.train.threads, n * dist.env().local_world_size);
    if (writer) std::fprintf(stderr, "sensitivity: threads %s\n", describe(t).c_str());
    return n;
  };

  std::vector<int> layers = c.layers;
  if (layers.empty())
    for (const auto& l : table.layers()) layers.push_back(l.index);
  std::vector<PlannedRun> plan;
  // The Hessian pass measures every layer at once: shard 0 does it all (its baseline is
  // the model's validation loss, the same for every repeat).
  if (c.shard_index == 0)
    for (int r = 0; r < (hessian ? 1 : c.baseline_repeats); ++r) plan.push_back(plan_baseline(c, base, r));
  for (const Probe& probe : c.probes)
    for (int i : hessian ? (c.shard_index == 0 ? layers : std::vector<int>{}) : shard_layers(layers, c.shard_index, c.shard_count))
      plan.push_back(plan_layer(c, base, table.at(i), probe));

  SweepSummary s;
  std::set<std::string> done;
  for (const auto& r : read_sweep_results(c.out)) done.insert(r.key());
  for (const auto& d : read_diverged_runs(c.out)) done.insert(d.row.key());  // recorded: not run again
  int todo = 0;
  for (const auto& p : plan) todo += done.count(p.row.key()) ? 0 : 1;
  std::fprintf(stderr, "sensitivity (%s): shard %d/%d, %zu runs, %d to do, %zu already in %s\n", method_name(c),
               c.shard_index, c.shard_count, plan.size(), todo, plan.size() - todo, results_path(c.out).c_str());
  const auto t0 = std::chrono::steady_clock::now();
  auto record = [&](const SweepRow& r) {
    if (writer) append_sweep_result(c.out, r);
    ++s.ran;
  };
  if (hessian && todo > 0) {
    std::vector<int> missing;
    for (const auto& p : plan)
      if (!p.row.is_baseline() && !done.count(p.row.key())) missing.push_back(p.row.layer);
    SweepRow baseline = plan.front().row;
    take_share();
    const auto rows =
        hessian_rows(estimator_config(c, model), c.method, missing, c.probes[0].bits, c.base, c.repeat, &baseline);
    const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    baseline.seconds = seconds;
    if (!done.count(baseline.key())) record(baseline);
    for (SweepRow r : rows) {
      r.seconds = seconds / rows.size();
      record(r);
    }
    std::fprintf(stderr, "sensitivity (%s): %zu layers, %d Hutchinson samples, %.0f s\n", method_name(c), rows.size(),
                 c.hessian_samples, seconds);
  } else if (todo > 0) {
    std::unique_ptr<PtqProbe> ptq;
    if (c.method == SweepMethod::Ptq || c.method == SweepMethod::PtqRaw)
      ptq = std::make_unique<PtqProbe>(estimator_config(c, model), base, c.method);
    for (const auto& p : plan) {
      if (done.count(p.row.key())) {
        ++s.skipped;
        continue;
      }
      std::fprintf(stderr, "sensitivity (%s): run %d of %d: %s %s\n", method_name(c), s.ran + 1, todo,
                   p.row.is_baseline() ? p.dir_name.c_str() : ("layer " + std::to_string(p.row.layer) + " (" + p.row.name + ")").c_str(),
                   p.row.is_baseline() ? c.base.c_str() : p.row.probe.c_str());
      const auto r0 = std::chrono::steady_clock::now();
      const int sharers = take_share();  // again before each run: a neighbour may have finished
      SweepRow r;
      try {
        r = ptq ? ptq->measure(p.row, p.bits) : run_one(c, model, p, sharers);
      } catch (const TrainingDiverged& d) {
        // Recorded and named (diverged.jsonl, report.md); the sweep goes on.
        const DivergedRun run{p.row, d.epoch(), d.retries(), d.tensor(), d.what()};
        if (writer) append_diverged_run(c.out, run);
        ++s.ran;
        ++s.diverged;
        std::fprintf(stderr, "sensitivity (%s): run %d of %d: %s\n", method_name(c), s.ran, todo, run.text().c_str());
        continue;
      }
      r.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - r0).count();
      record(r);
      const double elapsed = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
      std::fprintf(stderr, "sensitivity (%s): run %d of %d done: ESA %.4f (%.0f s); ETA %.0f s\n", method_name(c), s.ran,
                   todo, r.esa_score, r.seconds, elapsed / s.ran * (todo - s.ran));
    }
  }
  s.skipped = static_cast<int>(plan.size()) - todo;
  s.rows = read_sweep_results(c.out);
  return s;
}

}  // namespace sq
