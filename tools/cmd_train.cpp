#include <cstdio>

#include "cli_common.h"
#include "commands.h"
#include "train/checkpoint.h"
#include "data/preprocess.h"
#include "train/distributed.h"
#include "train/trainer.h"
#include "util/fs.h"
#include "util/progress.h"

namespace sq::cli {

int train(int argc, char** argv) {
  TrainConfig d;
  cxxopts::Options o("spacequant train", "Train Mobile-URSONet into a run directory: Float32, or quantization-aware training with --bits\n"
                    "(QAT defaults: --epochs 20 --lr 0.001 --milestones 7,15; usually with --init FLOAT.pt).");
  o.add_options()
    ("data", "dataset ROOT[:DOMAIN]", cxxopts::value<std::string>())
    ("out", "run directory", cxxopts::value<std::string>())
    ("bits", "bit-width config: float, int8, w<b>a<b>, paper or a JSON file", cxxopts::value<std::string>()->default_value("float"))
    ("calib-steps", "QAT: batches that calibrate the activation scales", cxxopts::value<int>()->default_value("8"))
    ("calibration", "QAT: initial activation scales by mse (least squared error) or percentile (99.999th)",
     cxxopts::value<std::string>()->default_value("mse"))
    ("init", "start from this checkpoint", cxxopts::value<std::string>()->default_value(""))
    ("epochs", "epochs", cxxopts::value<int>()->default_value(std::to_string(d.epochs)))
    ("batch", "batch size", cxxopts::value<int>()->default_value(std::to_string(d.batch)))
    ("lr", "initial learning rate", cxxopts::value<double>()->default_value("0.01"))
    ("momentum", "SGD momentum", cxxopts::value<double>()->default_value("0.9"))
    ("weight-decay", "SGD weight decay", cxxopts::value<double>()->default_value("4e-5"))
    ("milestones", "MultiStepLR milestones: fractions of the epochs (<1) or epoch numbers",
     cxxopts::value<std::string>()->default_value("0.5,0.75"))
    ("gamma", "MultiStepLR factor", cxxopts::value<double>()->default_value("0.1"))
    ("image-size", "network input HxW (with --init: the init's)", cxxopts::value<std::string>()->default_value("240x240"))
    ("ori-bins", "orientation bins per axis N (N^3 outputs; with --init: the init's)", cxxopts::value<int>()->default_value("16"))
    ("width-mult", "MobileNetV2 width multiplier (with --init: the init's)", cxxopts::value<double>()->default_value("1.0"))
    ("dropout", "dropout before the orientation head", cxxopts::value<double>()->default_value("0.2"))
    ("seed", "seed of split, init, shuffling and augmentation", cxxopts::value<uint64_t>()->default_value("1001"))
    ("split-seed", "the split's own seed (default: --seed), to repeat a run with another seed on one split",
     cxxopts::value<uint64_t>()->default_value("0"))
    ("split", "train and validate on this split.json (train / val filenames, e.g. compare-maps' DIR/split.json) "
              "instead of a seeded split", cxxopts::value<std::string>()->default_value(""))
    ("no-augment", "disable training augmentation")
    ("resume", "continue the run in --out from last.pt")
    ("stop-after", "stop after this many epochs in total (resume later)", cxxopts::value<int>()->default_value("0"))
    ("device", "cpu or cuda[:N]", cxxopts::value<std::string>()->default_value("cpu"))
    ("force", "overwrite a non-empty run directory");
  add_thread_options(o);
  add_data_parallel_options(o);
  add_retry_options(o, 0);
  cxxopts::ParseResult r;
  if (!parse_or_help(o, argc, argv, r)) return 0;
  require(r, "out");
  TrainConfig c;
  c.out = r["out"].as<std::string>();
  c.resume = r.count("resume") > 0;
  if (!c.resume) require(r, "data");
  if (r.count("data")) c.data = r["data"].as<std::string>();
  c.init = r["init"].as<std::string>();
  c.bits = r["bits"].as<std::string>();
  c.calib_steps = r["calib-steps"].as<int>();
  c.calibration = r["calibration"].as<std::string>();
  const bool qat = c.bits != "float";
  // Fine-tuning defaults for QAT unless the flags are given.
  c.epochs = qat && !r.count("epochs") ? QatDefaults::epochs : r["epochs"].as<int>();
  c.batch = r["batch"].as<int>();
  c.lr = qat && !r.count("lr") ? QatDefaults::lr : r["lr"].as<double>();
  c.momentum = r["momentum"].as<double>();
  c.weight_decay = r["weight-decay"].as<double>();
  c.milestones = qat && !r.count("milestones") ? QatDefaults::milestones()
                                               : parse_number_list("milestones", r["milestones"].as<std::string>());
  c.gamma = r["gamma"].as<double>();
  const ImageSize size = parse_image_size(r["image-size"].as<std::string>());
  c.model.image_h = size.h;
  c.model.image_w = size.w;
  c.model.ori_bins = r["ori-bins"].as<int>();
  c.model.width_mult = r["width-mult"].as<double>();
  c.model.dropout = r["dropout"].as<double>();
  // With --init the model flags not given are the init checkpoint's (a fine-tuning run
  // keeps its model; the size may still be changed on purpose).
  if (!c.init.empty() && !c.resume) {
    const ModelConfig from = read_checkpoint_meta(c.init).model;
    if (!r.count("image-size")) c.model.image_h = from.image_h, c.model.image_w = from.image_w;
    if (!r.count("ori-bins")) c.model.ori_bins = from.ori_bins;
    if (!r.count("width-mult")) c.model.width_mult = from.width_mult;
    if (!r.count("dropout")) c.model.dropout = from.dropout;
  }
  c.seed = r["seed"].as<uint64_t>();
  c.split_seed = r["split-seed"].as<uint64_t>();
  c.split_file = r["split"].as<std::string>();
  SQ_CHECK(c.split_file.empty() || file_exists(c.split_file), "--split '" << c.split_file << "' does not exist");
  c.augment = r.count("no-augment") == 0;
  c.stop_after = r["stop-after"].as<int>();
  c.device = r["device"].as<std::string>();
  c.threads = read_threads(r);
  c.workers = read_workers(r);
  c.force = r.count("force") > 0;
  read_data_parallel_options(r, c);
  read_retry_options(r, c);

  TrainResult res = sq::train(c);
  if (!res.history.empty() && Distributed::instance().rank() == 0) {
    std::printf("best epoch %d: val ESA %.4f, e_q %.2f deg, e_t %.3f m  (run directory: %s)\n", res.best_epoch,
                res.best.esa_score, res.best.e_q_deg, res.best.e_t_m, c.out.c_str());
  }
  return 0;
}

}  // namespace sq::cli
