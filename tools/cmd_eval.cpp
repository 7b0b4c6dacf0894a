#include <cstdio>
#include <nlohmann/json.hpp>

#include "cli_common.h"
#include "commands.h"
#include "export/integer_backbone.h"
#include "train/checkpoint.h"
#include "train/trainer.h"
#include "util/fs.h"
#include "util/progress.h"

namespace sq::cli {

namespace {

// Shared by eval and predict: the options that say which model runs on which images.
void add_model_data_options(cxxopts::Options& o, const std::string& default_split) {
  o.add_options()
    ("data", "dataset ROOT[:DOMAIN]", cxxopts::value<std::string>())
    ("checkpoint", "checkpoint (.pt)", cxxopts::value<std::string>())
    ("split", "val, train, test or real_test", cxxopts::value<std::string>()->default_value(default_split))
    ("engine", "torch (fake-quant / Float32) or int (the integer reference engine of the export, quantized checkpoints)",
     cxxopts::value<std::string>()->default_value("torch"))
    ("batch", "batch size", cxxopts::value<int>()->default_value("16"))
    ("threads", "intra-op threads (0 = all cores)", cxxopts::value<int>()->default_value("0"))
    ("workers", "loader threads", cxxopts::value<int>()->default_value("2"))
    ("device", "cpu or cuda[:N]", cxxopts::value<std::string>()->default_value("cpu"));
}

struct ModelRun {
  PoseMetrics metrics;
  std::vector<Prediction> predictions;
  std::vector<Sample> samples;
  Dataset dataset;
};

ModelRun run_model(const cxxopts::ParseResult& r) {
  require(r, "data");
  require(r, "checkpoint");
  const Engine engine = parse_engine(r["engine"].as<std::string>());
  set_threads(r["threads"].as<int>());
  const std::string ckpt = r["checkpoint"].as<std::string>();
  ModelRun run;
  run.dataset = open_dataset(r["data"].as<std::string>());
  LoadedCheckpoint loaded = load_checkpoint(ckpt);
  SQ_CHECK(engine != Engine::Integer || loaded.model->quantized(),
           "--engine int: checkpoint '" << ckpt << "' is Float32; the integer engine runs quantized checkpoints");
  run.samples = samples_for_split(run.dataset, ckpt, r["split"].as<std::string>());
  SQ_CHECK(!run.samples.empty(), "split '" << r["split"].as<std::string>() << "' of '"
                                           << r["data"].as<std::string>() << "' has no images");
  LoaderOptions lo;
  lo.batch_size = r["batch"].as<int>();
  lo.image_size = ImageSize{loaded.meta.model.image_h, loaded.meta.model.image_w};
  lo.workers = r["workers"].as<int>();
  DataLoader loader(run.samples, run.dataset.camera, lo);
  const torch::Device device = parse_device(r["device"].as<std::string>());
  loaded.model->to(device);
  OrientationBins bins(loaded.meta.model.ori_bins);
  BackboneFn backbone;
  if (engine == Engine::Integer) {
    auto integer = std::make_shared<IntegerBackbone>(*loaded.model);
    backbone = [integer](const torch::Tensor& images) { return integer->features(images); };
  }
  run.metrics = evaluate(loaded.model, loader, bins, device, &run.predictions, backbone);
  return run;
}

}  // namespace

int eval(int argc, char** argv) {
  cxxopts::Options o("spacequant eval", "ESA metrics of a checkpoint on a dataset split.");
  add_model_data_options(o, "val");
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
  add_model_data_options(o, "test");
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

}  // namespace sq::cli
