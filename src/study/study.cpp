#include "study/study.h"

#include <torch/torch.h>

#include <chrono>
#include <cstdio>
#include <filesystem>
#include <functional>
#include <nlohmann/json.hpp>
#include <set>

#include "codesign/codesign.h"
#include "export/exporter.h"
#include "export/dataflow/cost_model.h"
#include "export/hls/csim.h"
#include "export/rtl/rtlsim.h"
#include "export/engine/engine_agreement.h"
#include "export/engine/int_graph_runner.h"
#include "models/layer_table.h"
#include "quant/bitwidth_config.h"
#include "quant/fpga_spacepose_format.h"
#include "sensitivity/allocate.h"
#include "sensitivity/compare_maps.h"
#include "sensitivity/controls.h"
#include "sensitivity/fpga_budget.h"
#include "sensitivity/method_choice.h"
#include "sensitivity/plot.h"
#include "sensitivity/sweep.h"
#include "study/report.h"
#include "train/checkpoint.h"
#include "train/quant_diagnostics.h"
#include "train/evaluation.h"
#include "train/trainer.h"
#include "util/error.h"
#include "util/json_number.h"
#include "util/fs.h"
#include "util/load_governor.h"

namespace sq {

namespace fs = std::filesystem;

StudyConfig StudyConfig::for_scale(const std::string& scale) {
  StudyConfig c;
  c.scale = scale;
  if (scale == "quick") {
    c.model.image_h = c.model.image_w = 96;
  } else if (scale == "full") {
    c.model.image_h = c.model.image_w = 240;
    c.batch = 32;
    c.float_epochs = 30;
    c.qat_epochs = 20;
    c.sweep_epochs = 5;
    c.sweep_layers = "";
    c.rtlsim_images = 32;
    c.compare_budgets = {1.0, 0.7, 0.5};
    c.compare_seeds = 8;
    c.compare_random = 5;
    c.compare_epochs = c.qat_epochs;
    c.compare_controls_at_paper_budget = true;
    c.codesign_rates = {250, 375, 500, 750, 1000};
  } else {
    SQ_FAIL("--scale '" << scale << "': allowed: quick, full");
  }
  return c;
}

nlohmann::json study_config_to_json(const StudyConfig& c) {
  return {{"data", c.data},
          {"scale", c.scale},
          {"model", model_config_to_json(c.model)},
          {"batch", c.batch},
          {"float_epochs", c.float_epochs},
          {"float_lr", c.float_lr},
          {"qat_epochs", c.qat_epochs},
          {"qat_lr", c.qat_lr},
          {"sweep_epochs", c.sweep_epochs},
          {"sweep_layers", c.sweep_layers},
          {"ptq_images", c.ptq_images},
          {"hessian_samples", c.hessian_samples},
          {"rtlsim_images", c.rtlsim_images},
          {"allocation_method", c.allocation_method},
          {"candidates", c.candidates},
          {"compare",
           {{"budgets", c.compare_budgets},
            {"candidates", c.compare_candidates},
            {"seeds", c.compare_seeds},
            {"random", c.compare_random},
            {"epochs", c.compare_epochs},
            {"controls_at_paper_budget", c.compare_controls_at_paper_budget}}},
          {"codesign",
           {{"rates", c.codesign_rates}, {"deploy_size", {c.deploy_h, c.deploy_w}}, {"synthesis", c.codesign_synthesis}}},
          {"target_fps", c.target_fps},
          {"clock_mhz", c.clock_mhz},
          {"board", c.board},
          {"seed", c.seed}};
}

StudyConfig study_config_from_json(const nlohmann::json& j, const std::string& where) {
  StudyConfig c;
  try {
    c.data = j.at("data");
    c.scale = j.at("scale");
    c.model = model_config_from_json(j.at("model"), where);
    c.batch = json_number<decltype(c.batch)>(j.at("batch"), "'" + where + "': 'batch'");
    c.float_epochs = json_number<decltype(c.float_epochs)>(j.at("float_epochs"), "'" + where + "': 'float_epochs'");
    c.float_lr = json_number<double>(j.at("float_lr"), "'" + where + "': 'float_lr'");
    c.qat_epochs = json_number<decltype(c.qat_epochs)>(j.at("qat_epochs"), "'" + where + "': 'qat_epochs'");
    c.qat_lr = json_number<double>(j.at("qat_lr"), "'" + where + "': 'qat_lr'");
    c.sweep_epochs = json_number<decltype(c.sweep_epochs)>(j.at("sweep_epochs"), "'" + where + "': 'sweep_epochs'");
    c.sweep_layers = j.at("sweep_layers");
    if (j.contains("ptq_images")) c.ptq_images = json_number<int>(j["ptq_images"], "'" + where + "': 'ptq_images'");
    if (j.contains("rtlsim_images"))
      c.rtlsim_images = json_number<int>(j["rtlsim_images"], "'" + where + "': 'rtlsim_images'");
    if (j.contains("hessian_samples"))
      c.hessian_samples = json_number<int>(j["hessian_samples"], "'" + where + "': 'hessian_samples'");
    c.allocation_method = j.value("allocation_method", c.allocation_method);
    SQ_CHECK(j.at("candidates").is_array(), "'" << where << "': 'candidates' must be an array of bit widths");
    c.candidates.clear();
    for (const auto& b : j.at("candidates")) c.candidates.push_back(json_number<int>(b, "'" + where + "': 'candidates'"));
    if (j.contains("compare")) {  // studies from before the compare stage have none
      const auto& k = j.at("compare");
      const std::string w = "'" + where + "': 'compare'.";
      c.compare_budgets.clear();
      for (const auto& b : k.at("budgets")) c.compare_budgets.push_back(json_number<double>(b, w + "budgets"));
      c.compare_candidates.clear();
      for (const auto& b : k.at("candidates")) c.compare_candidates.push_back(json_number<int>(b, w + "candidates"));
      c.compare_seeds = json_number<int>(k.at("seeds"), w + "seeds");
      c.compare_random = json_number<int>(k.at("random"), w + "random");
      c.compare_epochs = json_number<int>(k.at("epochs"), w + "epochs");
      c.compare_controls_at_paper_budget = k.at("controls_at_paper_budget").get<bool>();
    } else {
      c.compare_budgets.clear();
    }
    if (j.contains("codesign")) {  // studies from before the codesign stage have none
      const auto& k = j.at("codesign");
      const std::string w = "'" + where + "': 'codesign'.";
      for (const auto& r : k.at("rates")) c.codesign_rates.push_back(json_number<double>(r, w + "rates"));
      c.deploy_h = json_number<int>(k.at("deploy_size").at(0), w + "deploy_size");
      c.deploy_w = json_number<int>(k.at("deploy_size").at(1), w + "deploy_size");
      c.codesign_synthesis = k.at("synthesis").get<bool>();
    } else {
      c.codesign_rates.clear();
    }
    c.target_fps = json_number<double>(j.at("target_fps"), "'" + where + "': 'target_fps'");
    c.clock_mhz = json_number<double>(j.at("clock_mhz"), "'" + where + "': 'clock_mhz'");
    c.board = j.at("board");
    c.seed = json_number<decltype(c.seed)>(j.at("seed"), "'" + where + "': 'seed'");
  } catch (const nlohmann::json::exception& e) {
    SQ_FAIL("'" << where << "': " << e.what());
  }
  return c;
}

std::string compare_budget_tag(double fraction) {
  char b[32];
  std::snprintf(b, sizeof b, "b%.3g", fraction);
  return b;
}

namespace {

// The study's paths, one place.
struct StudyPaths {
  std::string dir;
  std::string at(const std::string& rel) const { return join_path(dir, rel); }
  std::string best(const std::string& run) const { return at(run + "/best.pt"); }
};

TrainConfig train_config(const StudyConfig& c, const StudyPaths& p, const std::string& run) {
  TrainConfig t;
  t.data = c.data;
  t.out = p.at(run);
  t.model = c.model;
  t.batch = c.batch;
  t.seed = c.seed;
  t.threads = c.threads;
  t.workers = c.workers;
  t.device = c.device;
  t.retries = c.retries;
  t.retry_lr_factor = c.retry_lr_factor;
  if (run == "float") {
    t.epochs = c.float_epochs;
    t.lr = c.float_lr;
  } else {
    // "<map>_seed2": the same map trained with the next seed on the same split.
    const bool second = run.size() > 6 && run.compare(run.size() - 6, 6, "_seed2") == 0;
    const std::string map = second ? run.substr(0, run.size() - 6) : run;
    t.init = p.best("float");
    t.bits = map == "allocated" || map == "allocated_fpga" ? p.at(map + ".json") : map;
    t.seed = c.seed + (second ? 1 : 0);
    t.split_seed = c.seed;
    t.epochs = c.qat_epochs;
    t.lr = c.qat_lr;
    t.milestones = {0.7};
  }
  // A run a kill interrupted continues from its last epoch; one that never finished an
  // epoch starts over.
  t.resume = file_exists(join_path(t.out, "last.pt"));
  t.force = !t.resume;
  return t;
}

// Each run of compare-maps (the compare and codesign stages): QAT as the paper run, for
// compare_epochs; compare-maps sets the bits, and resumes or starts each run itself.
TrainConfig comparison_train_config(const StudyConfig& c, const StudyPaths& p) {
  TrainConfig t = train_config(c, p, "paper");
  t.epochs = c.compare_epochs;
  t.bits.clear();
  t.resume = t.force = false;
  return t;
}

void train_stage(const StudyConfig& c, const StudyPaths& p, const std::string& run) {
  const TrainResult r = train(train_config(c, p, run));
  std::printf("study %s: best epoch %d, val ESA %.4f\n", run.c_str(), r.best_epoch, r.best.esa_score);
}

void sensitivity_stage(const StudyConfig& c, const StudyPaths& p) {
  SweepConfig s;
  s.out = p.at("sensitivity");
  s.base = "int8";
  s.train = train_config(c, p, "int8");
  s.train.epochs = c.sweep_epochs;
  s.train.milestones = {};
  s.train.resume = false;
  s.train.force = false;
  s.ptq_images = c.ptq_images;
  s.hessian_samples = c.hessian_samples;
  // The paper's sweep on the chosen layers, then the cheap methods on every layer: the
  // QAT runs start from the Float32 model, the post-training probe from the int8 one.
  s.method = SweepMethod::Qat;
  s.init = p.best("float");
  s.layers = c.sweep_layers.empty() ? std::vector<int>{} : parse_layer_list(c.sweep_layers, 52);
  int ran = run_sweep(s).ran;
  s.layers = {};
  s.method = SweepMethod::Ptq;
  s.init = p.best("int8");
  ran += run_sweep(s).ran;
  s.method = SweepMethod::Hessian;
  s.init = p.best("float");
  const SweepSummary r = run_sweep(s);
  ran += r.ran;
  write_sweep_csv(join_path(s.out, "results.csv"), r.rows);
  plot_sweep(s.out, r.rows);
  write_sweep_report(join_path(s.out, "report.md"), r.rows, kDefaultTopK, read_diverged_runs(s.out));
  std::printf("study sensitivity: %d runs now, %zu rows\n", ran, r.rows.size());
}

// Weight bits from the allocation method's sensitivities within the paper config's
// weight memory; layers it did not measure keep the paper's bits; the paper map stays
// unless the predicted gain is outside the uncertainty.
// The method the allocation reads: the configured one, or with "auto" the one the sweep's
// own measurements rank best (its test-retest or its agreement with the QAT drops).
MethodChoice allocation_method(const StudyConfig& c, const std::vector<SweepRow>& rows, const LayerTable& table) {
  if (c.allocation_method != "auto") return {c.allocation_method, c.allocation_method + ": as configured (--allocation-method)"};
  return choose_allocation_method(rows, table);
}

void allocate_stage(const StudyConfig& c, const StudyPaths& p) {
  ModelConfig mc = c.model;
  const LayerTable table = LayerTable::build(mc);
  const BitWidthConfig paper = BitWidthConfig::preset("paper", table);
  const auto rows = read_sweep_results(p.at("sensitivity"));
  const MethodChoice choice = allocation_method(c, rows, table);
  std::printf("study allocate: sensitivities of %s\n", choice.reason.c_str());
  const SweepMethod method = parse_sweep_method(choice.method);
  double noise = 0;
  const auto costs = layer_costs(rows, table, method, &noise);
  std::vector<int> fixed(costs.size(), 0);
  for (int i : unmeasured_layers(costs)) fixed[i] = paper.layer(i).weight_bits;
  const Allocation best =
      allocate_budget(costs, table, weight_kbits(paper, table), c.candidates, paper.shared_act_bits(), fixed);
  const Allocation a = keep_reference_unless_better(best, costs, table, paper);
  // The same at equal FPGA resources: the LUT and BRAM18 of the paper map's units folded
  // for the target frame rate on the board (export/dataflow/layer_cost.h).
  const BudgetCosts fpga =
      fpga_costs(table, c.candidates, {paper.shared_act_bits()}, {c.target_fps, c.clock_mhz, board_by_name(c.board)}, {paper});
  const std::vector<double> resources = map_fpga_cost(fpga, paper);
  AllocationRequest req;
  req.weight_candidates = c.candidates;
  req.act_candidates = {paper.shared_act_bits()};
  req.shared_act_bits = paper.shared_act_bits();
  req.fixed = fixed;
  const Allocation fpga_best = allocate_with_costs(costs, table, fpga, resources, req);
  const Allocation f = keep_reference_unless_better(fpga_best, costs, table, paper);
  write_json_atomic(p.at("allocated_fpga.json"), f.config.to_json());
  write_json_atomic(p.at("allocated.json"), a.config.to_json());
  write_json_atomic(p.at("allocated_bit_width.json"), config_to_fpga_spacepose(a.config, table));
  write_json_atomic(p.at("allocation.json"), {{"method", choice.method},
                                              {"method_reason", choice.reason},
                                              {"baseline_spread", noise},
                                              {"weight_kbits", a.weight_kbits},
                                              {"paper_weight_kbits", weight_kbits(paper, table)},
                                              {"predicted_loss", a.predicted_loss},
                                              {"predicted_sigma", a.predicted_sigma},
                                              {"best_predicted_loss", best.predicted_loss},
                                              {"paper_predicted_loss", a.reference_loss},
                                              {"difference_sigma", a.difference_sigma},
                                              {"kept_paper_map", a.kept_reference},
                                              {"unmeasured_layers", unmeasured_layers(costs)},
                                              {"fpga",
                                               {{"budget_lut", resources[0]},
                                                {"budget_bram18", resources[1]},
                                                {"used", f.budget_used},
                                                {"weight_kbits", f.weight_kbits},
                                                {"predicted_loss", f.predicted_loss},
                                                {"predicted_sigma", f.predicted_sigma},
                                                {"best_predicted_loss", fpga_best.predicted_loss},
                                                {"difference_sigma", f.difference_sigma},
                                                {"kept_paper_map", f.kept_reference}}}});
  std::printf("study allocate (%s): %.1f kbits of weights (paper %.1f), predicted loss %.4g +- %.4g against the "
              "paper map's %.4g%s\n",
              choice.method.c_str(), a.weight_kbits, weight_kbits(paper, table), a.predicted_loss,
              a.predicted_sigma, a.reference_loss,
              a.kept_reference ? ": the gain is inside the uncertainty, the paper map is kept" : "");
}

nlohmann::json metrics_row(const std::string& name, const std::string& checkpoint, const std::string& engine,
                           const PoseMetrics& m) {
  nlohmann::json j = metrics_to_json(m);
  j["name"] = name;
  j["checkpoint"] = checkpoint;
  j["engine"] = engine;
  return j;
}

// Validation metrics of a checkpoint; `backbone` replaces its backbone (integer engine,
// csim, rtlsim). first_images > 0: only the split's first images, in one batch (so that
// a simulator streams them back to back in one run).
PoseMetrics evaluate_model(const StudyConfig& c, const std::string& ckpt, const BackboneFn& backbone = {},
                           int first_images = 0) {
  const FixedThreads same_threads;  // rows of one model must agree to the last digit
  const Dataset ds = open_dataset(c.data);
  std::vector<Sample> samples = samples_for_split(ds, ckpt, "val");
  CheckpointEvalOptions how{c.batch, c.workers, c.device};
  if (first_images > 0) {
    if (samples.size() > static_cast<size_t>(first_images)) samples.resize(first_images);
    how.batch = static_cast<int>(samples.size());
  }
  return evaluate_checkpoint(ckpt, samples, ds.camera, how, nullptr, backbone);
}

// A simulator of the exported design: the output codes of a batch of images (each
// [3, H, W] pixels), frames one after another; appends [C, h, w] to `shape`.
using CodeSimulator = std::function<std::vector<int32_t>(const std::vector<std::vector<float>>&, std::vector<int64_t>*)>;

// The backbone whose features are the simulated design's output codes (at the export's
// output scale), so that the float heads give the simulator's poses.
BackboneFn simulated_backbone(double scale, const CodeSimulator& simulate) {
  return [scale, simulate](const torch::Tensor& images) {
    const torch::Tensor x = images.to(torch::kCPU, torch::kFloat32).contiguous();
    std::vector<std::vector<float>> batch(x.size(0));
    for (int64_t i = 0; i < x.size(0); ++i) batch[i].assign(x[i].data_ptr<float>(), x[i].data_ptr<float>() + x[i].numel());
    std::vector<int64_t> shape{x.size(0)};
    std::vector<int32_t> codes = simulate(batch, &shape);
    const torch::Tensor t = torch::from_blob(codes.data(), shape, torch::kInt32);
    return features_from_codes({t.to(torch::kFloat64), scale}, images.device());
  };
}

double export_output_scale(const StudyPaths& p) {
  return read_json_file(p.at("export/export.json")).at("output").at("scale");
}

void eval_stage(const StudyConfig& c, const StudyPaths& p) {
  nlohmann::json rows = nlohmann::json::array();
  const std::vector<std::pair<std::string, std::string>> runs{
      {"Float32", "float"}, {"Int8 QAT", "int8"}, {"paper mixed QAT", "paper"}, {"allocated mixed QAT", "allocated"}};
  for (const auto& [name, run] : runs)
    rows.push_back(metrics_row(name, p.best(run), "torch", evaluate_model(c, p.best(run))));
  LoadedCheckpoint loaded = load_checkpoint(p.best("allocated"));
  auto integer = std::make_shared<IntGraphRunner>(*loaded.model);
  rows.push_back(metrics_row("allocated, integer engine", p.best("allocated"), "int",
                             evaluate_model(c, p.best("allocated"),
                                                 [integer](const torch::Tensor& x) { return integer->features(x); })));
  // Value by value: the integer graph against the exact evaluation (the report names the
  // first layer that differs, should one ever), and the fake-quant forward, measured.
  const Dataset ds = open_dataset(c.data);
  LoaderOptions lo;
  lo.batch_size = c.batch;
  lo.image_size = ImageSize{loaded.meta.model.image_h, loaded.meta.model.image_w};
  lo.workers = c.workers;
  DataLoader loader(samples_for_split(ds, p.best("allocated"), "val"), ds.camera, lo);
  const nlohmann::json agreement = agreement_to_json(measure_agreement(*loaded.model, loader));
  // The second seed of each map, and every quantized model's quantizer health.
  nlohmann::json seed_rows = nlohmann::json::array(), diagnostics = nlohmann::json::object();
  for (const auto& [name, run] : std::vector<std::pair<std::string, std::string>>{
           {"paper mixed QAT, seed 2", "paper_seed2"},
           {"allocated mixed QAT, seed 2", "allocated_seed2"},
           {"allocated (FPGA budget) mixed QAT", "allocated_fpga"},
           {"allocated (FPGA budget) mixed QAT, seed 2", "allocated_fpga_seed2"}})
    seed_rows.push_back(metrics_row(name, p.best(run), "torch", evaluate_model(c, p.best(run))));
  for (const char* run : {"int8", "paper", "allocated", "paper_seed2", "allocated_seed2", "allocated_fpga",
                          "allocated_fpga_seed2"}) {
    LoadedCheckpoint m = load_checkpoint(p.best(run));
    DataLoader val(samples_for_split(ds, p.best(run), "val"), ds.camera, lo);
    diagnostics[run] = quant_report_to_json(inspect_quantization(m.model, val, 0, torch::kCPU));
  }
  write_json_atomic(p.at("eval.json"), {{"split", "val"},
                                        {"rows", rows},
                                        {"seed_rows", seed_rows},
                                        {"diagnostics", diagnostics},
                                        {"agreement", agreement}});
  std::printf("study eval: %s\n", describe_comparison(agreement.at("integer_vs_exact"), "the integer graph").c_str());
}

void export_stage(const StudyConfig& c, const StudyPaths& p) {
  ExportOptions o;
  o.checkpoint = p.best("allocated");
  o.out = p.at("export");
  o.formats = {ExportFormat::Qonnx, ExportFormat::Int, ExportFormat::Hls, ExportFormat::Rtl};
  o.force = true;
  o.target_fps = c.target_fps;
  o.clock_mhz = c.clock_mhz;
  o.board = c.board;
  const ExportResult r = export_checkpoint(o);
  std::printf("study export: %.1f FPS estimated (%s)\n", r.folding->fps, r.folding->meets_target ? "target met" : "target not met");
}

// The HLS C++ on every validation image: its output codes, through the float heads,
// give the csim row; every code is also compared with the integer engine.
void csim_stage(const StudyConfig& c, const StudyPaths& p) {
  CsimOptions o;
  o.export_dir = p.at("export");
  CsimReport total;
  auto simulate = [&](const std::vector<std::vector<float>>& batch, std::vector<int64_t>* shape) {
    CsimReport r = run_csim(o, batch);
    total.images += r.images;
    total.codes += r.codes;
    total.mismatches += r.mismatches;
    for (const auto& m : r.first_mismatches)
      if (total.first_mismatches.size() < 5) total.first_mismatches.push_back(m);
    total.units = r.units;
    total.estimated_cycles = r.estimated_cycles;
    total.simulated_cycles = r.simulated_cycles;
    total.estimated_bottleneck = r.estimated_bottleneck;
    total.simulated_bottleneck = r.simulated_bottleneck;
    total.executable = r.executable;
    total.build_seconds += r.build_seconds;
    total.run_seconds += r.run_seconds;
    shape->insert(shape->end(), r.output_shape.begin(), r.output_shape.end());
    return std::move(r.output_codes);
  };
  const PoseMetrics m = evaluate_model(c, p.best("allocated"), simulated_backbone(export_output_scale(p), simulate));
  nlohmann::json j = csim_report_json(total);
  j["metrics"] = metrics_row("allocated, csim (HLS C++)", p.best("allocated"), "csim", m);
  write_json_atomic(p.at("csim.json"), j);
  std::printf("study csim: %d images, %lld codes, %lld differ from the integer engine\n", total.images,
              static_cast<long long>(total.codes), static_cast<long long>(total.mismatches));
}

// The same design as Verilog, cycle by cycle, on the first validation images streamed
// back to back: its output codes through the float heads give the rtlsim row, beside
// the allocated model's row on the same images; every code is also compared with the
// integer engine; the measured frame rate against the folding's, the FIFOs' occupancy.
void rtlsim_stage(const StudyConfig& c, const StudyPaths& p) {
  if (c.rtlsim_images <= 0) {
    write_json_atomic(p.at("rtlsim.json"), {{"skipped", "rtlsim_images is 0"}});
    std::printf("study rtlsim: skipped (rtlsim_images 0)\n");
    return;
  }
  RtlsimOptions o;
  o.export_dir = p.at("export");
  o.jobs = std::max(1, c.threads);
  RtlsimReport r;
  auto simulate = [&](const std::vector<std::vector<float>>& batch, std::vector<int64_t>* shape) {
    SQ_CHECK(r.frames == 0, "study rtlsim: the validation images came in more than one batch");
    r = run_rtlsim(o, batch);
    if (r.deadlock) write_json_atomic(p.at("rtlsim.json"), rtlsim_report_json(r));
    SQ_CHECK(!r.deadlock, "study rtlsim: " << r.deadlock_detail);
    shape->insert(shape->end(), r.output_shape.begin(), r.output_shape.end());
    return r.output_codes;
  };
  const std::string ckpt = p.best("allocated");
  const PoseMetrics m = evaluate_model(c, ckpt, simulated_backbone(export_output_scale(p), simulate), c.rtlsim_images);
  const PoseMetrics reference = evaluate_model(c, ckpt, {}, c.rtlsim_images);
  const std::string images = "first " + std::to_string(r.frames) + " val images";
  nlohmann::json j = rtlsim_report_json(r);
  j["metrics"] = metrics_row("allocated, rtlsim (Verilog), " + images, ckpt, "rtlsim", m);
  j["reference_metrics"] = metrics_row("allocated mixed QAT, " + images, ckpt, "torch", reference);
  write_json_atomic(p.at("rtlsim.json"), j);
  std::printf("study rtlsim: %d frames, %lld codes, %lld differ from the integer engine; ESA %.6f (torch on the same "
              "images %.6f); %.1f FPS measured, %lld clocks a frame (estimated %lld)\n",
              r.frames, static_cast<long long>(r.codes), static_cast<long long>(r.mismatches), m.esa_score,
              reference.esa_score, r.fps, static_cast<long long>(r.interval_cycles),
              static_cast<long long>(r.estimated_cycles));
}

// Per budget fraction: the maps (the allocation, the paper map at budget 1, the controls
// of equal cost below it) written to DIR/compare/maps/, compared by compare-maps in
// DIR/compare/bF/; then the Pareto figures and table of all budgets in DIR/compare/.
void compare_stage(const StudyConfig& c, const StudyPaths& p) {
  if (c.compare_budgets.empty()) {
    std::printf("study compare: no budgets (--compare-budgets none), nothing to compare\n");
    return;
  }
  const LayerTable table = LayerTable::build(c.model);
  const BitWidthConfig paper = BitWidthConfig::preset("paper", table);
  // The allocate stage's method (its choice with auto).
  const std::string method = read_json_file(p.at("allocation.json")).at("method");
  const auto costs = layer_costs(read_sweep_results(p.at("sensitivity")), table, parse_sweep_method(method));
  AllocationRequest req;
  req.weight_candidates = c.compare_candidates;
  req.act_candidates = {paper.shared_act_bits()};
  req.shared_act_bits = paper.shared_act_bits();
  req.fixed.assign(costs.size(), 0);
  for (int i : unmeasured_layers(costs)) req.fixed[i] = paper.layer(i).weight_bits;
  const BudgetCosts memory = weight_memory_costs(table);
  const std::string maps_dir = p.at("compare/maps");
  fs::create_directories(maps_dir);
  std::vector<nlohmann::json> comparisons;
  std::vector<std::string> names;
  for (const double f : c.compare_budgets) {
    const std::string tag = compare_budget_tag(f);
    const std::vector<double> budgets{weight_kbits(paper, table) * f};
    std::vector<std::pair<std::string, std::string>> maps;
    auto add = [&](const std::string& name, const BitWidthConfig& bits) {
      const std::string path = join_path(maps_dir, tag + "_" + name + ".json");
      write_json_atomic(path, bits.to_json());
      maps.emplace_back(name, path);
    };
    const bool paper_budget = f >= 1.0 - 1e-9;
    // At the paper budget the study's own allocation (Table I's map), else a fresh one.
    add("allocated", paper_budget ? BitWidthConfig::load(p.at("allocated.json"), table)
                                  : allocate_with_costs(costs, table, memory, budgets, req).config);
    if (paper_budget) add("paper", paper);
    if (!paper_budget || c.compare_controls_at_paper_budget) {
      ControlRequest which;
      which.uniform = which.reversed = true;
      which.random = c.compare_random;
      which.seed = c.seed;
      for (const ControlMap& m : control_maps(costs, table, memory, budgets, req, which)) add(m.name, m.allocation.config);
    }
    CompareMapsConfig cm;
    cm.out = p.at("compare/" + tag);
    cm.maps = maps;
    cm.seeds = c.compare_seeds;
    cm.train = comparison_train_config(c, p);
    cm.target_fps = c.target_fps;
    cm.clock_mhz = c.clock_mhz;
    cm.board = c.board;
    cm.resume = file_exists(join_path(cm.out, "config.json"));  // a killed stage continues
    cm.force = !cm.resume;
    std::printf("study compare: %.3g of the paper map's weight memory (%.1f kbits), %zu maps x %d seeds\n", f,
                budgets[0], maps.size(), c.compare_seeds);
    comparisons.push_back(run_compare_maps(cm));
    names.push_back(tag);
  }
  write_pareto_figure(comparisons, "weight_kbits", p.at("compare/pareto_kbits.png"));
  write_pareto_figure(comparisons, "lut", p.at("compare/pareto_lut.png"));
  write_file_atomic(p.at("compare/pareto.md"), pareto_table_markdown(comparisons, names));
}

// The frame rate / accuracy frontier on the board, the paper map at the target rate as
// the reference, trained like the compare stage's runs.
void codesign_stage(const StudyConfig& c, const StudyPaths& p) {
  if (c.codesign_rates.empty()) {
    std::printf("study codesign: no rates (--codesign-rates none), no frontier\n");
    return;
  }
  CodesignConfig d;
  d.out = p.at("codesign");
  d.sensitivity = p.at("sensitivity");
  d.method = read_json_file(p.at("allocation.json")).at("method");  // the allocate stage's
  d.rates = c.codesign_rates;
  d.board = c.board;
  d.clock_mhz = c.clock_mhz;
  d.deploy_h = c.deploy_h;
  d.deploy_w = c.deploy_w;
  d.weight_candidates = c.compare_candidates;  // with 2 bits: at 240x240 3..8 bits do not fit (codesign.h)
  d.random_controls = std::min(c.compare_random, 1);
  d.control_seed = c.seed;
  d.reference_fps = c.target_fps;
  d.measure_frames = c.rtlsim_images > 0 ? std::min(c.rtlsim_images, 3) : 0;
  d.measure_synthesis = c.codesign_synthesis;
  d.jobs = std::max(1, c.threads);
  d.compare.seeds = c.compare_seeds;
  d.compare.train = comparison_train_config(c, p);
  d.resume = file_exists(join_path(d.out, "codesign.json"));  // a killed stage continues
  d.force = !d.resume;
  const nlohmann::json f = run_codesign(d);
  std::printf("study codesign: %s\n", f.at("answer").at("line").get<std::string>().c_str());
}

// The stages in order, each with what runs it: the one list of them.
using StageFn = std::function<void(const StudyConfig&, const StudyPaths&)>;
const std::vector<std::pair<std::string, StageFn>>& stage_table() {
  static const std::vector<std::pair<std::string, StageFn>> stages = [] {
    const auto training = [](const std::string& run) {
      return std::pair<std::string, StageFn>{run, [run](const StudyConfig& c, const StudyPaths& p) { train_stage(c, p, run); }};
    };
    return std::vector<std::pair<std::string, StageFn>>{
        training("float"),          training("int8"),
        {"sensitivity", sensitivity_stage},
        {"allocate", allocate_stage},
        training("paper"),          training("allocated"),
        training("paper_seed2"),    training("allocated_seed2"),
        training("allocated_fpga"), training("allocated_fpga_seed2"),
        {"eval", eval_stage},
        {"export", export_stage},
        {"csim", csim_stage},
        {"rtlsim", rtlsim_stage},
        {"compare", compare_stage},
        {"codesign", codesign_stage}};
  }();
  return stages;
}

// What run_study refuses before it writes anything; errors name the flag and the value.
void check_study_config(const StudyConfig& c) {
  SQ_CHECK(c.allocation_method == "auto" || c.allocation_method == "qat" || c.allocation_method == "ptq" ||
               c.allocation_method == "hessian",
           "study: --allocation-method '" << c.allocation_method
                                          << "': allowed: auto, qat, ptq, hessian (the methods the sensitivity stage runs)");
  for (size_t i = 0; i < c.codesign_rates.size(); ++i)
    SQ_CHECK(c.codesign_rates[i] > 0 && (i == 0 || c.codesign_rates[i] > c.codesign_rates[i - 1]),
             "study: --codesign-rates: " << c.codesign_rates[i] << ": allowed: frame rates above 0, rising");
  SQ_CHECK(c.codesign_rates.empty() || (c.deploy_h > 0 && c.deploy_w > 0), "study: --deploy-size " << c.deploy_h << "x" << c.deploy_w << " is not an input size");
  for (const double f : c.compare_budgets)
    SQ_CHECK(f > 0 && f <= 1, "study: --compare-budgets: " << f << " is not a fraction of the paper map's weight memory; "
                                                              "allowed: (0, 1]");
  SQ_CHECK(c.compare_seeds >= 1 && c.compare_random >= 0 && c.compare_epochs >= 1,
           "study: --compare-seeds " << c.compare_seeds << ", --compare-random " << c.compare_random << ", --compare-epochs "
                                     << c.compare_epochs << ": allowed: seeds and epochs >= 1, random >= 0");
}

}  // namespace

const std::vector<std::string>& study_stages() {
  static const std::vector<std::string> names = [] {
    std::vector<std::string> n;
    for (const auto& [name, run] : stage_table()) n.push_back(name);
    return n;
  }();
  return names;
}

nlohmann::json read_study_state(const std::string& path) {
  nlohmann::json state = read_json_file(path);
  SQ_CHECK(state.is_object() && state.contains("config") && state["config"].is_object(),
           "'" << path << "': a study state must be an object with a 'config' object");
  if (!state.contains("stages")) state["stages"] = nlohmann::json::object();
  SQ_CHECK(state["stages"].is_object(), "'" << path << "': 'stages' must be an object");
  for (const auto& [stage, done] : state["stages"].items()) {
    SQ_CHECK(done.is_object() && done.contains("seconds"), "'" << path << "': stage '" << stage << "' has no 'seconds'");
    json_number<double>(done["seconds"], "'" + path + "': stage '" + stage + "' 'seconds'");
  }
  return state;
}

StudyResult run_study(const StudyConfig& requested) {
  SQ_CHECK(!requested.out.empty(), "study: --out is required");
  const StudyPaths p{requested.out};
  const std::string state_path = p.at("study.json");
  nlohmann::json state;
  StudyConfig c = requested;
  if (requested.resume) {
    SQ_CHECK(file_exists(state_path), "--resume: '" << state_path << "' does not exist (nothing to resume)");
    state = read_study_state(state_path);
    // The study's own config wins; only how it runs comes from the flags.
    c = study_config_from_json(state["config"], state_path);
    c.out = requested.out;
    c.threads = requested.threads;
    c.workers = requested.workers;
    c.device = requested.device;
    c.retries = requested.retries;
    c.retry_lr_factor = requested.retry_lr_factor;
    c.resume = true;
    check_study_config(c);
  } else {
    check_study_config(c);
    SQ_CHECK(!requested.data.empty(), "study: --data is required");
    prepare_output_dir(c.out, c.force, "study directory");
    // --force starts over: no stage may pick up a previous study's runs.
    for (const char* old : {"float", "int8", "sensitivity", "paper", "allocated", "paper_seed2", "allocated_seed2",
                            "allocated_fpga", "allocated_fpga_seed2", "allocated_fpga.json", "export",
                            "allocated.json", "allocated_bit_width.json", "allocation.json", "eval.json", "csim.json", "rtlsim.json",
                            "compare", "codesign", "report.md"})
      fs::remove_all(p.at(old));
    state = {{"format", "spacequant.study/1"}, {"config", study_config_to_json(c)}, {"stages", nlohmann::json::object()}};
    write_json_atomic(state_path, state);
  }
  StudyResult result;
  for (const auto& [stage, run_stage] : stage_table()) {
    if (state["stages"].contains(stage)) {
      std::printf("study %s: done before (%.0f s), skipped\n", stage.c_str(), state["stages"][stage]["seconds"].get<double>());
      result.skipped.push_back(stage);
      continue;
    }
    std::printf("== study stage %s\n", stage.c_str());
    std::fflush(stdout);
    const auto t0 = std::chrono::steady_clock::now();
    run_stage(c, p);
    const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    state["stages"][stage] = {{"seconds", seconds}};
    write_json_atomic(state_path, state);  // the stage counts as done only now
    result.ran.push_back(stage);
  }
  result.report = p.at("report.md");
  write_file_atomic(result.report, study_report(p.dir, state));
  return result;
}

}  // namespace sq
