#include "benchmark/bench.h"

#include <sys/resource.h>
#include <torch/torch.h>

#include <algorithm>
#include <chrono>
#include <filesystem>
#include <functional>
#include <nlohmann/json.hpp>

#include "data/dataset.h"
#include "data/loader.h"
#include "export/ir/from_model.h"
#include "export/dataflow/fifo_sim.h"
#include "export/dataflow/folding.h"
#include "export/dataflow/units.h"
#include "export/formats/int_format.h"
#include "export/engine/int_graph_runner.h"
#include "export/ir/passes.h"
#include "export/rtl/codegen.h"
#include "export/rtl/rtlsim.h"
#include "models/ursonet.h"
#include "quant/quant_modules.h"
#include "quant/quantized_ursonet.h"
#include "seu/campaign.h"
#include "seu/design_memories.h"
#include "train/distributed.h"
#include "train/loss.h"
#include "train/orientation.h"
#include "util/allocator.h"
#include "util/checksum.h"
#include "util/error.h"
#include "util/fs.h"
#include "util/cpus.h"
#include "util/load_governor.h"

namespace sq {

namespace {

// The streamlined export graph of a quantized model whose activation scales are
// calibrated on `images` (what the seu and rtlsim benchmarks run on).
ExportGraph calibrated_graph(const ModelConfig& mc, const BitWidthConfig& bits, const torch::Tensor& images,
                             const char* what) {
  MobileURSONet model = make_ursonet(mc, bits);
  SQ_CHECK(model->quantized(), "bench " << what << " needs --bits of a quantized config");
  model->eval();
  start_calibration(*model);
  {
    torch::NoGradGuard g;
    model->forward(images);
  }
  finish_calibration(*model);
  return streamline(build_export_graph(*model));
}

double peak_rss_mb() {
  rusage u{};
  getrusage(RUSAGE_SELF, &u);
  return u.ru_maxrss / 1024.0;  // Linux reports KiB
}

// Times `step` after `warmup` untimed calls; fills the common fields.
nlohmann::json time_steps(const BenchConfig& c, const std::function<void()>& step) {
  for (int i = 0; i < c.warmup; ++i) {
    adapt_threads();
    step();
  }
  std::vector<double> s;
  for (int i = 0; i < c.steps; ++i) {
    adapt_threads();  // as training's loader does between batches; outside the timing
    auto t0 = std::chrono::steady_clock::now();
    step();
    s.push_back(std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count());
  }
  std::vector<double> sorted = s;
  std::sort(sorted.begin(), sorted.end());
  const double median = sorted.size() % 2 ? sorted[sorted.size() / 2]
                                          : 0.5 * (sorted[sorted.size() / 2 - 1] + sorted[sorted.size() / 2]);
  return {{"what", c.what},
          {"bits", c.bits},
          {"engine", c.engine},
          {"int_path", c.engine == "int" ? c.int_path : ""},
          {"batch", c.batch},
          {"image_size", std::to_string(c.image_h) + "x" + std::to_string(c.image_w)},
          {"threads", at::get_num_threads()},
          {"steps", c.steps},
          {"median_s", median},
          {"min_s", sorted.front()},
          {"max_s", sorted.back()},
          {"images_per_s", c.batch / median},
          {"peak_rss_mb", peak_rss_mb()},
          {"allocator", active_allocator()}};
}

}  // namespace

nlohmann::json run_bench(const BenchConfig& c) {
  SQ_CHECK(c.steps >= 1 && c.batch >= 1, "bench: --steps and --batch must be at least 1");
  set_threads(c.threads);
  torch::manual_seed(0);
  ModelConfig mc;
  mc.image_h = c.image_h;
  mc.image_w = c.image_w;
  mc.ori_bins = c.ori_bins;
  mc.width_mult = c.width_mult;
  const auto images = torch::rand({c.batch, 3, c.image_h, c.image_w});
  const BitWidthConfig bits = BitWidthConfig::load(c.bits, LayerTable::build(mc));

  if (c.what == "train-step") {
    MobileURSONet model = make_ursonet(mc, bits);
    model->train();
    OrientationBins bins(c.ori_bins);
    auto q = torch::randn({c.batch, 4});
    q = q / q.norm(2, 1, true);
    const auto labels = bins.soft_labels(q);
    const auto t = torch::rand({c.batch, 3}) + torch::tensor({0.0, 0.0, 5.0});
    torch::optim::SGD opt(model->parameters(), torch::optim::SGDOptions(0.01).momentum(0.9));
    return time_steps(c, [&] {
      auto [logits, pos] = model->forward(images);
      auto loss = pose_loss(logits, labels, pos, t, 1.0, bins.usable_indices());
      opt.zero_grad();
      loss.total.backward();
      opt.step();
    });
  }
  if (c.what == "infer") {
    MobileURSONet model = make_ursonet(mc, bits);
    model->eval();
    torch::NoGradGuard g;
    // fake-quant: training's forward, which evaluation no longer uses (the baseline the
    // exact evaluation is measured against).
    if (c.engine == "fake-quant") {
      SQ_CHECK(model->quantized(), "bench infer --engine fake-quant needs --bits of a quantized config");
      return time_steps(c, [&] { model->forward(images); });
    }
    const Engine engine = parse_engine(c.engine);
    if (engine == Engine::Torch && !model->quantized()) return time_steps(c, [&] { model->forward(images); });
    if (engine == Engine::Torch) {  // what eval runs: the exact evaluation
      const ExactEvaluator exact(*model);
      return time_steps(c, [&] { model->heads(exact.features(images)); });
    }
    SQ_CHECK(model->quantized(), "bench infer --engine int needs --bits of a quantized config");
    const IntGraphRunner integer(*model, parse_integer_path(c.int_path));
    return time_steps(c, [&] { model->heads(integer.features(images)); });
  }
  if (c.what == "seu") {
    // One step: a design-scope campaign of `trials` single upsets (weights, thresholds,
    // streams) on `batch` frames of a calibrated quantized model, as `seu` runs it.
    const ExportGraph g = calibrated_graph(mc, bits, images, "seu");
    const DesignMemories mem =
        design_memories(g, solve_folding(dataflow_units(g), 250, 187.5, board_by_name("zcu104")));
    const FaultSimulator sim(g, mem, images);
    const PoseReadout readout(g);
    const std::vector<Pose> truth = readout.poses(sim.golden_output());
    CampaignOptions o;
    o.scope = CampaignScope::Design;
    o.trials = c.trials;
    nlohmann::json j = time_steps(c, [&] {
      run_campaign(sim, readout, truth, o);
      ++o.seed;
    });
    j["trials"] = c.trials;
    j["trials_per_s"] = c.trials / j["median_s"].get<double>();
    return j;
  }
  if (c.what == "rtlsim") {
    // One step: `batch` frames through the verilated RTL design of a calibrated quantized
    // model folded for 250 FPS at 187.5 MHz (the Verilator build, cached by the design's
    // sources, is timed once, outside the steps).
    const ExportGraph g = calibrated_graph(mc, bits, images, "rtlsim");
    const FoldingPlan plan = solve_folding(dataflow_units(g), 250, 187.5, board_by_name("zcu104"));
    const std::string dir = (std::filesystem::temp_directory_path() / "sq_bench_rtlsim").string();
    std::filesystem::create_directories(dir + "/int");
    write_int_graph(g, dir + "/int");
    const std::string fingerprint = fnv1a_hex(read_text_file(dir + "/int/graph.json"));
    for (const auto& [path, text] : generate_rtl(g, plan, simulate_fifos(plan), fingerprint)) {
      const std::string file = dir + "/rtl/" + path;
      std::filesystem::create_directories(std::filesystem::path(file).parent_path());
      write_file_atomic(file, text);
    }
    std::vector<std::vector<float>> frames(c.batch);
    const torch::Tensor x = images.contiguous();
    for (int i = 0; i < c.batch; ++i) frames[i].assign(x[i].data_ptr<float>(), x[i].data_ptr<float>() + x[i].numel());
    RtlsimOptions o;
    o.export_dir = dir;
    o.jobs = std::max(1, c.threads);
    const RtlsimReport built = run_rtlsim(o, {frames[0]});
    SQ_CHECK(built.bit_exact(), "bench rtlsim: the design is not bit-exact: " << rtlsim_report_text(built));
    RtlsimReport last;
    nlohmann::json j = time_steps(c, [&] { last = run_rtlsim(o, frames); });
    j["verilator_build_s"] = built.build_seconds;
    j["rebuilt"] = built.rebuilt;
    j["cycles_per_step"] = last.cycles;
    j["cycles_per_s"] = last.cycles_per_second;
    j["interval_cycles"] = last.interval_cycles;
    j["fps_at_clock"] = last.fps;
    j["bit_exact"] = last.bit_exact();
    return j;
  }
  if (c.what == "loader") {
    SQ_CHECK(!c.data.empty(), "bench loader needs --data ROOT");
    Dataset ds = open_dataset(c.data);
    LoaderOptions lo;
    lo.batch_size = c.batch;
    lo.image_size = ImageSize{c.image_h, c.image_w};
    lo.shuffle = true;
    lo.augment = true;
    lo.workers = c.workers;
    DataLoader loader(ds.train, ds.camera, lo);
    int epoch = 0;
    loader.start_epoch(epoch);
    Batch b;
    return time_steps(c, [&] {
      if (!loader.next(b)) {
        loader.start_epoch(++epoch);
        SQ_CHECK(loader.next(b), "bench loader: dataset '" << c.data << "' has fewer images than one batch");
      }
    });
  }
  if (c.what == "allreduce") {
    // One step's gradient all-reduce by the trainer's GradientReducer (its buckets, launched
    // from the gradient hooks), after a backward that costs next to nothing; run under
    // torchrun / srun. Gloo's ring moves 2 (N - 1) / N of the bytes through each rank.
    Distributed& dist = Distributed::instance();
    SQ_CHECK(dist.active(), "bench allreduce: launch it with two or more processes (torchrun or srun)");
    MobileURSONet model = make_ursonet(mc, bits);
    GradientReducer reducer(dist, model->parameters(true));
    auto j = time_steps(c, [&] {
      torch::Tensor sum = torch::zeros({});
      for (const auto& p : model->parameters()) sum = sum + p.sum();
      sum.backward();
      reducer.finish();
    });
    const double bytes = static_cast<double>(reducer.bytes_per_step());
    j["world_size"] = dist.world_size();
    j["backend"] = dist.backend();
    j["bytes_per_step"] = bytes;
    j["buckets"] = reducer.buckets();
    j["bus_gb_per_s"] = bytes * 2.0 * (dist.world_size() - 1) / dist.world_size() / j["median_s"].get<double>() / 1e9;
    j.erase("images_per_s");
    return j;
  }
  SQ_FAIL("bench '" << c.what << "': allowed: train-step, infer, loader, allreduce, seu, rtlsim");
}

}  // namespace sq
