#include <cstdio>
#include <nlohmann/json.hpp>

#include "cli_common.h"
#include "commands.h"
#include "export/engine/engine_agreement.h"
#include "export/engine/int_graph_runner.h"
#include "train/checkpoint.h"
#include "train/quant_diagnostics.h"
#include "train/device.h"
#include "train/evaluation.h"
#include "util/fs.h"
#include "util/cpus.h"

namespace sq::cli {

namespace {

// Shared by eval, predict and agreement: which model runs on which images.
void add_model_data_options(cxxopts::Options& o, const std::string& default_split, bool engines) {
  o.add_options()
    ("data", "dataset ROOT[:DOMAIN]", cxxopts::value<std::string>())
    ("checkpoint", "checkpoint (.pt)", cxxopts::value<std::string>())
    ("split", "val, train, test or real_test", cxxopts::value<std::string>()->default_value(default_split))
    ("batch", "batch size", cxxopts::value<int>()->default_value("16"));
  add_thread_options(o);
  if (engines)
    o.add_options()
      ("engine", "torch (the model in libtorch: Float32, or a quantized checkpoint's exact evaluation) or int (the "
                 "export's integer graph, quantized checkpoints); both give the same codes",
       cxxopts::value<std::string>()->default_value("torch"))
      ("device", "cpu or cuda[:N] (a quantized checkpoint's backbone runs on the CPU)",
       cxxopts::value<std::string>()->default_value("cpu"));
}

struct ModelData {
  LoadedCheckpoint loaded;
  Dataset dataset;
  std::vector<Sample> samples;
  std::unique_ptr<DataLoader> loader;
};

ModelData open_model_data(const cxxopts::ParseResult& r) {
  require(r, "data");
  require(r, "checkpoint");
  set_threads(read_threads(r));
  const std::string ckpt = r["checkpoint"].as<std::string>();
  ModelData m;
  m.dataset = open_dataset(r["data"].as<std::string>());
  m.loaded = load_checkpoint(ckpt);
  m.samples = samples_for_split(m.dataset, ckpt, r["split"].as<std::string>());
  SQ_CHECK(!m.samples.empty(), "split '" << r["split"].as<std::string>() << "' of '" << r["data"].as<std::string>()
                                         << "' has no images");
  LoaderOptions lo;
  lo.batch_size = r["batch"].as<int>();
  lo.image_size = ImageSize{m.loaded.meta.model.image_h, m.loaded.meta.model.image_w};
  lo.workers = read_workers(r);
  m.loader = std::make_unique<DataLoader>(m.samples, m.dataset.camera, lo);
  return m;
}

struct ModelRun {
  PoseMetrics metrics;
  std::vector<Prediction> predictions;
  std::vector<Sample> samples;
  Dataset dataset;
};

ModelRun run_model(const cxxopts::ParseResult& r) {
  const Engine engine = parse_engine(r["engine"].as<std::string>());
  ModelData m = open_model_data(r);
  const std::string ckpt = r["checkpoint"].as<std::string>();
  SQ_CHECK(engine != Engine::Integer || m.loaded.model->quantized(),
           "--engine int: checkpoint '" << ckpt << "' is Float32; the integer engine runs quantized checkpoints");
  const torch::Device device = parse_device(r["device"].as<std::string>());
  m.loaded.model->to(device);
  OrientationBins bins(m.loaded.meta.model.ori_bins);
  BackboneFn backbone;  // torch: evaluate()'s own (exact for a quantized checkpoint)
  if (engine == Engine::Integer) {
    auto integer = std::make_shared<IntGraphRunner>(*m.loaded.model);
    backbone = [integer](const torch::Tensor& images) { return integer->features(images); };
  }
  ModelRun run;
  run.metrics = evaluate(m.loaded.model, *m.loader, bins, device, &run.predictions, backbone);
  run.samples = std::move(m.samples);
  run.dataset = std::move(m.dataset);
  return run;
}

}  // namespace

int eval(int argc, char** argv) {
  cxxopts::Options o("spacequant eval", "ESA metrics of a checkpoint on a dataset split.");
  add_model_data_options(o, "val", true);
  o.add_options()("json", "also write the metrics here", cxxopts::value<std::string>())(
      "baseline", "also report the constant predictor (mean training pose)");
  cxxopts::ParseResult r;
  if (!parse_or_help(o, argc, argv, r)) return 0;
  ModelRun run = run_model(r);
  nlohmann::json out = metrics_to_json(run.metrics);
  if (r.count("baseline")) {
    const std::string ckpt = r["checkpoint"].as<std::string>();
    ConstantPredictor cp = fit_constant_predictor(samples_for_split(run.dataset, ckpt, "train"));
    PoseMetrics base = evaluate_constant(cp, run.samples);
    out["constant_predictor"] = metrics_to_json(base);
    out["ratio_to_constant"] = {{"esa_score", run.metrics.esa_score / base.esa_score},
                                {"e_q_deg", run.metrics.e_q_deg / base.e_q_deg},
                                {"e_t_m", run.metrics.e_t_m / base.e_t_m}};
  }
  std::printf("%s\n", out.dump(2).c_str());
  if (r.count("json")) write_json_atomic(r["json"].as<std::string>(), out);
  return 0;
}

int predict(int argc, char** argv) {
  cxxopts::Options o("spacequant predict", "Kelvins submission CSV (filename,q0,q1,q2,q3,x,y,z).");
  add_model_data_options(o, "test", true);
  o.add_options()("out", "submission CSV to write", cxxopts::value<std::string>());
  cxxopts::ParseResult r;
  if (!parse_or_help(o, argc, argv, r)) return 0;
  require(r, "out");
  ModelRun run = run_model(r);
  write_submission_csv(r["out"].as<std::string>(), run.predictions);
  std::printf("wrote %zu predictions to %s\n", run.predictions.size(), r["out"].as<std::string>().c_str());
  if (run.metrics.count > 0) std::printf("%s\n", metrics_to_json(run.metrics).dump(2).c_str());
  return 0;
}

int agreement(int argc, char** argv) {
  cxxopts::Options o("spacequant agreement",
                     "Codes of every quantized value of a quantized checkpoint's backbone: its exact evaluation (what "
                     "eval reports) against the export's integer graph (must be equal) and training's fake-quant "
                     "forward (measured).");
  add_model_data_options(o, "val", false);
  o.add_options()("json", "also write the per-value counts here", cxxopts::value<std::string>());
  cxxopts::ParseResult r;
  if (!parse_or_help(o, argc, argv, r)) return 0;
  ModelData m = open_model_data(r);
  SQ_CHECK(m.loaded.model->quantized(),
           "agreement: checkpoint '" << r["checkpoint"].as<std::string>() << "' is Float32; it needs a quantized one");
  const nlohmann::json j = agreement_to_json(measure_agreement(*m.loaded.model, *m.loader));
  std::printf("%lld images\n", static_cast<long long>(j.at("images").get<int64_t>()));
  std::printf("%-34s %12s %14s %14s\n", "value", "codes", "integer differ", "fake-q differ");
  const auto& iv = j.at("integer_vs_exact").at("values");
  const auto& fv = j.at("fake_quant_vs_exact").at("values");
  for (size_t k = 0; k < iv.size(); ++k) {
    int64_t fake = -1;
    for (const auto& v : fv)
      if (v.at("name") == iv[k].at("name")) fake = v.at("differ");
    std::printf("%-34s %12lld %14lld %14s\n", iv[k].at("name").get<std::string>().c_str(),
                static_cast<long long>(iv[k].at("codes").get<int64_t>()),
                static_cast<long long>(iv[k].at("differ").get<int64_t>()),
                fake < 0 ? "-" : std::to_string(fake).c_str());
  }
  std::printf("%s.\n%s.\n", describe_comparison(j.at("integer_vs_exact"), "The integer graph").c_str(),
              describe_comparison(j.at("fake_quant_vs_exact"), "The fake-quant forward").c_str());
  if (r.count("json")) write_json_atomic(r["json"].as<std::string>(), j);
  return j.at("integer_vs_exact").at("differ").get<int64_t>() == 0 ? 0 : 1;
}

int inspect(int argc, char** argv) {
  cxxopts::Options o("spacequant inspect",
                     "Per activation quantizer of a quantized checkpoint on real images: scale, codes at the low and "
                     "high ends of the range, zeros, distinct codes; per layer the weights' quantization error. "
                     "Flags dead quantizers (all codes equal), heavy clipping and a constant backbone output; exit "
                     "status 1 when any is found.");
  add_model_data_options(o, "val", false);
  o.add_options()
    ("batches", "batches to inspect (0 = the whole split)", cxxopts::value<int>()->default_value("0"))
    ("json", "also write the report here", cxxopts::value<std::string>());
  cxxopts::ParseResult r;
  if (!parse_or_help(o, argc, argv, r)) return 0;
  ModelData m = open_model_data(r);
  SQ_CHECK(m.loaded.model->quantized(),
           "inspect: checkpoint '" << r["checkpoint"].as<std::string>() << "' is Float32; it has no quantizers");
  const QuantReport rep = inspect_quantization(m.loaded.model, *m.loader, r["batches"].as<int>(), torch::kCPU);
  std::fputs(rep.to_text().c_str(), stdout);
  const auto warnings = rep.warnings();
  for (const auto& w : warnings) std::printf("WARNING: %s\n", w.c_str());
  if (warnings.empty()) std::printf("no dead quantizer, no heavy clipping (> %.0f%% at an end), the output varies\n",
                                    100 * kHeavyClipping);
  if (r.count("json")) write_json_atomic(r["json"].as<std::string>(), quant_report_to_json(rep));
  return warnings.empty() ? 0 : 1;
}

}  // namespace sq::cli
