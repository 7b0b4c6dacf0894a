#include "cli_common.h"

#include <cstdio>
#include <sstream>

#include "data/preprocess.h"
#include "sensitivity/compare_maps.h"
#include "train/trainer.h"
#include "util/error.h"

namespace sq::cli {

bool parse_or_help(cxxopts::Options& options, int argc, char** argv, cxxopts::ParseResult& out) {
  options.add_options()("h,help", "show this help");
  out = options.parse(argc, argv);
  if (out.count("help")) {
    std::printf("%s\n", options.help().c_str());
    return false;
  }
  SQ_CHECK(out.unmatched().empty(), "unexpected argument '" << out.unmatched().front() << "'");
  return true;
}

std::vector<double> parse_number_list(const std::string& flag, const std::string& text) {
  std::vector<double> out;
  std::stringstream ss(text);
  std::string item;
  while (std::getline(ss, item, ',')) {
    try {
      size_t used = 0;
      out.push_back(std::stod(item, &used));
      SQ_CHECK(used == item.size(), "");
    } catch (...) {
      SQ_FAIL("--" << flag << " '" << text << "': '" << item << "' is not a number (expected e.g. 0.5,0.75)");
    }
  }
  return out;
}

std::vector<int> parse_int_list(const std::string& flag, const std::string& text) {
  std::vector<int> out;
  for (double v : parse_number_list(flag, text)) {
    SQ_CHECK(v == static_cast<double>(static_cast<int>(v)), "--" << flag << " '" << text << "': " << v << " is not a whole number");
    out.push_back(static_cast<int>(v));
  }
  return out;
}

void require(const cxxopts::ParseResult& r, const std::string& flag) {
  SQ_CHECK(r.count(flag), "--" << flag << " is required");
}

void add_thread_options(cxxopts::Options& options, bool workers) {
  options.add_options()("threads", "intra-op threads (0 = from the process's CPUs: OMP_NUM_THREADS, "
                                   "SLURM_CPUS_PER_TASK, else its affinity mask; see spacequant info)",
                        cxxopts::value<int>()->default_value("0"));
  if (workers)
    options.add_options()("workers", "loader threads: auto (from the process's CPUs) or N (0 = decode in the calling thread)",
                          cxxopts::value<std::string>()->default_value("auto"));
}

int read_threads(const cxxopts::ParseResult& r) { return r["threads"].as<int>(); }  // choose_threads checks it

int read_workers(const cxxopts::ParseResult& r) {
  const std::string v = r["workers"].as<std::string>();
  if (v == "auto") return -1;
  size_t used = 0;
  int n = -1;
  try {
    n = std::stoi(v, &used);
  } catch (const std::exception&) {
    used = 0;
  }
  SQ_CHECK(used == v.size() && n >= 0 && n <= 1024, "--workers '" << v << "': allowed: auto or an integer 0..1024");
  return n;
}

void add_data_parallel_options(cxxopts::Options& options) {
  options.add_options("data parallel (launched by torchrun or srun)")
    ("dist-backend", "gloo or nccl (default: nccl on CUDA, gloo on the CPU)", cxxopts::value<std::string>()->default_value(""))
    ("dist-timeout", "seconds a collective or the rendezvous may wait before it is an error",
     cxxopts::value<int>()->default_value("1800"))
    ("sync-bn", "batch norm statistics over the global batch (default: each process's own batch)");
}

void read_data_parallel_options(const cxxopts::ParseResult& r, TrainConfig& c) {
  c.dist_backend = r["dist-backend"].as<std::string>();
  c.dist_timeout = r["dist-timeout"].as<int>();
  c.sync_bn = r.count("sync-bn") > 0;
}

void add_retry_options(cxxopts::Options& options, int retries) {
  options.add_options("Divergence")
    ("retries", "restarts of a diverged run (non-finite loss or parameter, collapsed scale) from its last good "
                "checkpoint at a lower learning rate; 0: a divergence is an error",
     cxxopts::value<int>()->default_value(std::to_string(retries)))
    ("retry-lr-factor", "each restart's learning rate, of the one before",
     cxxopts::value<double>()->default_value("0.3"));
}

void read_retry_options(const cxxopts::ParseResult& r, TrainConfig& c) {
  c.retries = r["retries"].as<int>();
  c.retry_lr_factor = r["retry-lr-factor"].as<double>();
}

void add_qat_run_options(cxxopts::Options& options, const std::string& milestones) {
  options.add_options("QAT runs")
    ("data", "dataset ROOT[:DOMAIN]", cxxopts::value<std::string>())
    ("init", "Float32 checkpoint every run starts from", cxxopts::value<std::string>())
    ("epochs", "QAT epochs per run", cxxopts::value<int>()->default_value(std::to_string(QatDefaults::epochs)))
    ("milestones", "MultiStepLR milestones (fractions of the epochs or epoch numbers)",
     cxxopts::value<std::string>()->default_value(milestones))
    ("lr", "initial learning rate", cxxopts::value<double>()->default_value(std::to_string(QatDefaults::lr)))
    ("batch", "batch size", cxxopts::value<int>()->default_value("8"))
    ("image-size", "network input HxW (default: the checkpoint's)", cxxopts::value<std::string>()->default_value(""))
    ("calib-steps", "batches that calibrate the activation scales", cxxopts::value<int>()->default_value("8"))
    ("seed", "seed of shuffling and augmentation (of the first run)", cxxopts::value<uint64_t>()->default_value("1001"))
    ("no-augment", "disable training augmentation")
    ("device", "cpu or cuda[:N]", cxxopts::value<std::string>()->default_value("cpu"));
  add_thread_options(options);
  add_data_parallel_options(options);
  add_retry_options(options, 2);
}

void read_deploy_size(const cxxopts::ParseResult& r, int& h, int& w) {
  h = w = 0;
  if (!r.count("deploy-size") || r["deploy-size"].as<std::string>().empty()) return;
  const ImageSize s = parse_image_size(r["deploy-size"].as<std::string>());
  h = s.h;
  w = s.w;
}

void read_qat_run_options(const cxxopts::ParseResult& r, TrainConfig& t) {
  for (const char* f : {"data", "init"}) require(r, f);
  t.data = r["data"].as<std::string>();
  t.init = r["init"].as<std::string>();
  t.epochs = r["epochs"].as<int>();
  t.milestones = parse_number_list("milestones", r["milestones"].as<std::string>());
  t.lr = r["lr"].as<double>();
  t.batch = r["batch"].as<int>();
  t.model.image_h = t.model.image_w = 0;  // 0: the checkpoint's
  if (!r["image-size"].as<std::string>().empty()) {
    const ImageSize s = parse_image_size(r["image-size"].as<std::string>());
    t.model.image_h = s.h;
    t.model.image_w = s.w;
  }
  t.calib_steps = r["calib-steps"].as<int>();
  t.seed = r["seed"].as<uint64_t>();
  t.augment = r.count("no-augment") == 0;
  t.threads = read_threads(r);
  t.workers = read_workers(r);
  t.device = r["device"].as<std::string>();
  read_data_parallel_options(r, t);
  read_retry_options(r, t);
}

void add_paired_comparison_options(cxxopts::Options& options) {
  const CompareMapsConfig d;
  options.add_options("paired comparison")
    ("seeds", "paired seeds per map (seed, seed+1, ...)", cxxopts::value<int>()->default_value(std::to_string(d.seeds)))
    ("selection-split", "where each run's checkpoint is chosen", cxxopts::value<std::string>()->default_value("val"))
    ("report-split", "test (labelled), holdout (of the training images) or auto (test when labelled)",
     cxxopts::value<std::string>()->default_value(d.report_split))
    ("holdout-fraction", "holdout: of the init's training images", cxxopts::value<double>()->default_value("0.15"))
    ("margin", "equivalence margin in ESA", cxxopts::value<double>()->default_value("0.02"))
    ("bootstrap", "bootstrap resamples", cxxopts::value<int>()->default_value(std::to_string(d.bootstrap_resamples)));
  add_qat_run_options(options, "0.35,0.75");
}

void read_paired_comparison_options(const cxxopts::ParseResult& r, CompareMapsConfig& c) {
  read_qat_run_options(r, c.train);
  c.seeds = r["seeds"].as<int>();
  c.selection_split = r["selection-split"].as<std::string>();
  c.report_split = r["report-split"].as<std::string>();
  c.holdout_fraction = r["holdout-fraction"].as<double>();
  c.margin = r["margin"].as<double>();
  c.bootstrap_resamples = r["bootstrap"].as<int>();
}

}  // namespace sq::cli
