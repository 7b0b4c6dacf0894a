#include <cstdio>

#include "cli_common.h"
#include "commands.h"
#include "data/preprocess.h"
#include "study/study.h"
#include "train/trainer.h"

namespace sq::cli {

int study(int argc, char** argv) {
  cxxopts::Options o("spacequant study",
                     "The paper's pipeline on a dataset: Float32, Int8 QAT, sensitivity sweep, allocation, mixed QAT, "
                     "evaluation, export, csim; then DIR/report.md. Every knob overrides the scale's value.");
  o.add_options()
    ("data", "dataset ROOT[:DOMAIN]", cxxopts::value<std::string>())
    ("out", "study directory", cxxopts::value<std::string>())
    ("scale", "quick or full (the paper's protocol)", cxxopts::value<std::string>()->default_value("quick"))
    ("resume", "continue a study: finished stages are skipped")
    ("force", "start over in a non-empty --out")
    ("image-size", "network input HxW", cxxopts::value<std::string>())
    ("width-mult", "MobileNetV2 width multiplier", cxxopts::value<double>())
    ("ori-bins", "orientation bins per axis", cxxopts::value<int>())
    ("batch", "batch size", cxxopts::value<int>())
    ("float-epochs", "Float32 training epochs", cxxopts::value<int>())
    ("float-lr", "Float32 learning rate", cxxopts::value<double>())
    ("qat-epochs", "epochs of each QAT run", cxxopts::value<int>())
    ("qat-lr", "QAT learning rate", cxxopts::value<double>())
    ("sweep-epochs", "epochs of each sensitivity run", cxxopts::value<int>())
    ("sweep-layers", "layers of the qat sweep (\"0-51\", \"0,6,12\", \"roles\")", cxxopts::value<std::string>())
    ("ptq-images", "ptq sweep: batch-norm re-estimation images", cxxopts::value<int>())
    ("rtlsim-images", "rtlsim stage: validation frames through the Verilog design (0: skip the stage)", cxxopts::value<int>())
    ("hessian-samples", "hessian sweep: Hutchinson samples", cxxopts::value<int>())
    ("compare-budgets", "compare stage: fractions of the paper map's weight memory, e.g. 1.0,0.7 ('none': no "
                        "comparison)", cxxopts::value<std::string>())
    ("compare-seeds", "compare stage: paired seeds per map", cxxopts::value<int>())
    ("compare-random", "compare stage: random maps of equal cost per budget below 1", cxxopts::value<int>())
    ("compare-epochs", "compare stage: QAT epochs of each run", cxxopts::value<int>())
    ("allocation-method", "whose sensitivities the allocation uses: auto (the one the sweep's measurements rank best), "
                          "qat, ptq or hessian", cxxopts::value<std::string>())
    ("codesign-rates", "codesign stage: frame rates of the frontier, e.g. 250,500,1000 ('none': no stage; the quick "
                       "scale's default)", cxxopts::value<std::string>())
    ("deploy-size", "codesign stage: HxW the designs are priced and folded for", cxxopts::value<std::string>())
    ("no-codesign-synth", "codesign stage: no synth-rtl (Yosys) of the chosen design")
    ("target-fps", "frame rate of the folding", cxxopts::value<double>())
    ("clock-mhz", "accelerator clock", cxxopts::value<double>())
    ("board", "zcu104 or ultra96", cxxopts::value<std::string>())
    ("seed", "split, shuffling, augmentation, init", cxxopts::value<uint64_t>())
    ("device", "cpu or cuda[:N]", cxxopts::value<std::string>()->default_value("cpu"));
  add_thread_options(o);
  add_retry_options(o, 2);
  cxxopts::ParseResult r;
  if (!parse_or_help(o, argc, argv, r)) return 0;
  require(r, "out");
  StudyConfig c = StudyConfig::for_scale(r["scale"].as<std::string>());
  if (r.count("data")) c.data = r["data"].as<std::string>();
  c.out = r["out"].as<std::string>();
  c.resume = r.count("resume") > 0;
  c.force = r.count("force") > 0;
  if (r.count("image-size")) {
    const ImageSize s = parse_image_size(r["image-size"].as<std::string>());
    c.model.image_h = s.h;
    c.model.image_w = s.w;
  }
  if (r.count("width-mult")) c.model.width_mult = r["width-mult"].as<double>();
  if (r.count("ori-bins")) c.model.ori_bins = r["ori-bins"].as<int>();
  if (r.count("batch")) c.batch = r["batch"].as<int>();
  if (r.count("float-epochs")) c.float_epochs = r["float-epochs"].as<int>();
  if (r.count("float-lr")) c.float_lr = r["float-lr"].as<double>();
  if (r.count("qat-epochs")) c.qat_epochs = r["qat-epochs"].as<int>();
  if (r.count("qat-lr")) c.qat_lr = r["qat-lr"].as<double>();
  if (r.count("sweep-epochs")) c.sweep_epochs = r["sweep-epochs"].as<int>();
  if (r.count("sweep-layers")) c.sweep_layers = r["sweep-layers"].as<std::string>();
  if (r.count("ptq-images")) c.ptq_images = r["ptq-images"].as<int>();
  if (r.count("rtlsim-images")) c.rtlsim_images = r["rtlsim-images"].as<int>();
  if (r.count("hessian-samples")) c.hessian_samples = r["hessian-samples"].as<int>();
  if (r.count("compare-budgets")) {
    const std::string text = r["compare-budgets"].as<std::string>();
    c.compare_budgets = text == "none" ? std::vector<double>{} : parse_number_list("compare-budgets", text);
  }
  if (r.count("compare-seeds")) c.compare_seeds = r["compare-seeds"].as<int>();
  if (r.count("compare-random")) c.compare_random = r["compare-random"].as<int>();
  if (r.count("compare-epochs")) c.compare_epochs = r["compare-epochs"].as<int>();
  if (r.count("allocation-method")) c.allocation_method = r["allocation-method"].as<std::string>();  // run_study checks it
  if (r.count("codesign-rates")) {
    const std::string text = r["codesign-rates"].as<std::string>();
    c.codesign_rates = text == "none" ? std::vector<double>{} : parse_number_list("codesign-rates", text);
  }
  if (r.count("deploy-size")) read_deploy_size(r, c.deploy_h, c.deploy_w);
  if (r.count("no-codesign-synth")) c.codesign_synthesis = false;
  if (r.count("target-fps")) c.target_fps = r["target-fps"].as<double>();
  if (r.count("clock-mhz")) c.clock_mhz = r["clock-mhz"].as<double>();
  if (r.count("board")) c.board = r["board"].as<std::string>();
  if (r.count("seed")) c.seed = r["seed"].as<uint64_t>();
  c.threads = read_threads(r);
  c.workers = read_workers(r);
  TrainConfig retry;
  read_retry_options(r, retry);
  c.retries = retry.retries;
  c.retry_lr_factor = retry.retry_lr_factor;
  c.device = r["device"].as<std::string>();
  const StudyResult res = run_study(c);
  std::printf("study: %zu stages ran, %zu were done before; report: %s\n", res.ran.size(), res.skipped.size(),
              res.report.c_str());
  return 0;
}

}  // namespace sq::cli
