#include "train/trainer.h"

#include <torch/torch.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <nlohmann/json.hpp>
#include <optional>
#include <sstream>

#include "quant/quant_modules.h"
#include "quant/quantized_ursonet.h"
#include "train/checkpoint.h"
#include "train/device.h"
#include "train/distributed.h"
#include "train/divergence.h"
#include "train/evaluation.h"
#include "train/initialization.h"
#include "train/loss.h"
#include "train/quant_diagnostics.h"
#include "util/cpus.h"
#include "util/error.h"
#include "util/fs.h"
#include "util/progress.h"

namespace fs = std::filesystem;

namespace sq {

// ---------------------------------------------------------------- configuration

nlohmann::json train_config_to_json(const TrainConfig& c) {
  return {{"data", c.data},
          {"init", c.init},
          {"bits", c.bits},
          {"calib_steps", c.calib_steps},
          {"calibration", c.calibration},
          {"model", model_config_to_json(c.model)},
          {"epochs", c.epochs},
          {"batch", c.batch},
          {"lr", c.lr},
          {"momentum", c.momentum},
          {"weight_decay", c.weight_decay},
          {"milestones", c.milestones},
          {"gamma", c.gamma},
          {"beta", c.beta},
          {"ori_smooth", c.ori_smooth},
          {"seed", c.seed},
          {"split_seed", c.split_seed},
          {"split_file", c.split_file},
          {"augment", c.augment},
          {"world_size", c.world_size},
          {"sync_bn", c.sync_bn}};
}

TrainConfig train_config_from_json(const nlohmann::json& j, const std::string& where) {
  TrainConfig c;
  try {
    c.data = j.at("data").get<std::string>();
    c.init = j.value("init", "");
    c.bits = j.value("bits", "float");
    c.calib_steps = j.value("calib_steps", 8);
    c.calibration = j.value("calibration", "percentile");  // runs written before mse were percentile
    c.model = model_config_from_json(j.at("model"), where + ": model");
    c.epochs = j.at("epochs").get<int>();
    c.batch = j.at("batch").get<int>();
    c.lr = j.at("lr").get<double>();
    c.momentum = j.at("momentum").get<double>();
    c.weight_decay = j.at("weight_decay").get<double>();
    c.milestones = j.at("milestones").get<std::vector<double>>();
    c.gamma = j.at("gamma").get<double>();
    c.beta = j.at("beta").get<double>();
    c.ori_smooth = j.at("ori_smooth").get<double>();
    c.seed = j.at("seed").get<uint64_t>();
    c.split_seed = j.value("split_seed", uint64_t{0});
    c.split_file = j.value("split_file", "");
    c.augment = j.at("augment").get<bool>();
    c.world_size = j.value("world_size", 1);
    c.sync_bn = j.value("sync_bn", false);
  } catch (const nlohmann::json::exception& e) {
    SQ_FAIL(where << ": bad training config: " << e.what());
  }
  return c;
}

std::vector<int> milestone_epochs(const TrainConfig& c) {
  std::vector<int> out;
  for (double m : c.milestones) {
    SQ_CHECK(m > 0, "milestone " << m << " must be positive (a fraction of the epochs < 1, or an epoch number)");
    out.push_back(m < 1.0 ? static_cast<int>(std::lround(m * c.epochs)) : static_cast<int>(m));
  }
  std::sort(out.begin(), out.end());
  return out;
}

double learning_rate_at(const TrainConfig& c, int epoch) {
  double lr = c.lr;
  for (int m : milestone_epochs(c))
    if (epoch >= m) lr *= c.gamma;
  return lr;
}

namespace {

void check_config(const TrainConfig& c) {
  SQ_CHECK(c.epochs > 0, "--epochs " << c.epochs << ": must be at least 1");
  SQ_CHECK(c.batch > 0, "--batch " << c.batch << ": must be at least 1");
  SQ_CHECK(c.lr > 0, "--lr " << c.lr << ": must be positive");
  SQ_CHECK(c.model.ori_bins >= 2, "--ori-bins " << c.model.ori_bins << ": must be at least 2");
  SQ_CHECK(c.dist_timeout >= 1, "--dist-timeout " << c.dist_timeout << ": must be at least 1 second");
  SQ_CHECK(c.calib_steps >= 0, "--calib-steps " << c.calib_steps << ": must be 0 or more");
  parse_calibration(c.calibration);  // validates
  SQ_CHECK(!c.data.empty(), "--data is required");
  SQ_CHECK(!c.out.empty(), "--out is required");
  milestone_epochs(c);  // validates
}

nlohmann::json metrics_record(const EpochRecord& r) {
  return {{"epoch", r.epoch}, {"lr", r.lr}, {"train_loss", r.train_loss}, {"seconds", r.seconds},
          {"val", metrics_to_json(r.val)}};
}

EpochRecord record_from_json(const nlohmann::json& j) {
  EpochRecord r;
  r.epoch = j.at("epoch");
  r.lr = j.at("lr");
  r.train_loss = j.at("train_loss");
  r.seconds = j.at("seconds");
  const auto& v = j.at("val");
  r.val.esa_score = v.at("esa_score");
  r.val.e_q_deg = v.at("e_q_deg");
  r.val.e_t_m = v.at("e_t_m");
  r.val.e_t_norm = v.value("e_t_norm", 0.0);
  r.val.count = v.at("count");
  return r;
}

void write_metrics_csv(const std::string& path, const std::vector<EpochRecord>& history) {
  std::ostringstream os;
  os << "epoch,lr,train_loss,val_esa,val_e_q_deg,val_e_t_m,seconds\n";
  char line[256];
  for (const auto& r : history) {
    std::snprintf(line, sizeof line, "%d,%.6g,%.6f,%.6f,%.4f,%.4f,%.2f\n", r.epoch, r.lr, r.train_loss,
                  r.val.esa_score, r.val.e_q_deg, r.val.e_t_m, r.seconds);
    os << line;
  }
  write_file_atomic(path, os.str());
}

void copy_file_atomic(const std::string& from, const std::string& to) {
  const std::string tmp = to + ".tmp.copy";
  fs::copy_file(from, tmp, fs::copy_options::overwrite_existing);
  fs::rename(tmp, to);
}

LoaderOptions loader_options(const ModelConfig& m, int batch, int workers, uint64_t seed) {
  LoaderOptions o;
  o.batch_size = batch;
  o.image_size = ImageSize{m.image_h, m.image_w};
  o.workers = workers;
  o.seed = seed;
  return o;
}

// The quantizers' health on two validation batches (train/quant_diagnostics.h): every
// warning on stderr, the report beside the checkpoints. A collapsed model must be loud.
void check_quantizers(MobileURSONet& model, DataLoader& val, const torch::Device& device, const std::string& when,
                      const std::string& out_dir) {
  if (!model->quantized()) return;
  const QuantReport rep = inspect_quantization(model, val, 2, device);
  const auto warnings = rep.warnings();  // a constant output comes first
  for (size_t i = 0; i < warnings.size(); ++i)
    std::fprintf(stderr, "%s %s: %s\n", i == 0 && rep.constant_output() ? "WARNING (COLLAPSED MODEL)" : "WARNING",
                 when.c_str(), warnings[i].c_str());
  nlohmann::json j = quant_report_to_json(rep);
  j["when"] = when;
  write_json_atomic(join_path(out_dir, "quant_report.json"), j);
}

// SGD with the quantizer scales in their own group without weight decay (as LSQ).
std::unique_ptr<torch::optim::SGD> make_optimizer(MobileURSONet& model, const TrainConfig& c) {
  std::vector<torch::Tensor> weights, scales;
  for (auto& p : model->named_parameters(true))
    (model->quantized() && is_quantizer_state(p.key()) ? scales : weights).push_back(p.value());
  const auto opts = torch::optim::SGDOptions(c.lr).momentum(c.momentum).weight_decay(c.weight_decay);
  std::vector<torch::optim::OptimizerParamGroup> groups;
  groups.emplace_back(weights, std::make_unique<torch::optim::SGDOptions>(opts));
  if (!scales.empty()) {
    auto no_decay = opts;
    no_decay.weight_decay(0);
    groups.emplace_back(scales, std::make_unique<torch::optim::SGDOptions>(no_decay));
  }
  return std::make_unique<torch::optim::SGD>(std::move(groups), opts);
}

}  // namespace



namespace {

// Rank r validates images r, r + W, r + 2W...: every image once over the job.
std::vector<Sample> share_of(const std::vector<Sample>& samples, const Distributed& dist) {
  std::vector<Sample> out;
  for (size_t i = dist.rank(); i < samples.size(); i += dist.world_size()) out.push_back(samples[i]);
  return out;
}

// Averaged gradients keep every rank's parameters bitwise equal; a rank whose are not
// (a missed step, a different build) stops the job rather than train on silently.
void check_ranks_agree(MobileURSONet& model, Distributed& dist, const std::string& when) {
  const uint64_t mine = state_fingerprint(model), scales = state_fingerprint(model, StateSet::QuantizerScales);
  auto t = torch::tensor({static_cast<int64_t>(mine)}, torch::kInt64);
  dist.broadcast({t}, 0, "parameter fingerprint broadcast");
  const uint64_t rank0 = static_cast<uint64_t>(t.item<int64_t>());
  std::fprintf(stderr, "data parallel: rank %d after %s: parameters %016llx, quantizer scales %016llx\n", dist.rank(),
               when.c_str(), static_cast<unsigned long long>(mine), static_cast<unsigned long long>(scales));
  SQ_CHECK(mine == rank0, "data parallel: after " << when << " rank " << dist.rank()
                                                  << "'s parameters differ from rank 0's: the ranks diverged");
}

std::vector<torch::Tensor> model_state(MobileURSONet& model) {
  std::vector<torch::Tensor> all = model->parameters(true);
  for (const auto& b : model->buffers(true)) all.push_back(b);
  return all;
}

}  // namespace

namespace {

// Fault injection for the tests of divergence handling (docs/training.md): with
// SPACEQUANT_FAULT_LR="SUBSTRING=FACTOR" every start or resume of a run whose directory
// contains SUBSTRING trains at FACTOR times its learning rate (config.json keeps its own).
double fault_lr_factor(const std::string& out) {
  const char* v = std::getenv("SPACEQUANT_FAULT_LR");
  if (!v || !*v) return 1.0;
  const std::string text = v;
  const size_t eq = text.rfind('=');
  double factor = 0;
  try {
    factor = eq == std::string::npos ? 0 : std::stod(text.substr(eq + 1));
  } catch (const std::exception&) {
  }
  SQ_CHECK(eq != std::string::npos && eq > 0 && factor > 0,
           "SPACEQUANT_FAULT_LR='" << text << "' is not SUBSTRING=FACTOR (a run directory's part, a factor above 0)");
  return out.find(text.substr(0, eq)) != std::string::npos ? factor : 1.0;
}

// The files of a run directory.
struct RunPaths {
  std::string config, split, last, best, metrics;
  explicit RunPaths(const std::string& out)
      : config(join_path(out, "config.json")),
        split(join_path(out, "split.json")),
        last(join_path(out, "last.pt")),
        best(join_path(out, "best.pt")),
        metrics(join_path(out, "metrics.csv")) {}
};

// The run's configuration: the flags, or on --resume the run's own config.json with only
// how it runs (threads, device, stop, the collective's settings) taken from the flags.
TrainConfig run_config(const TrainConfig& requested, const RunPaths& paths, const Distributed& dist) {
  TrainConfig c = requested;
  if (c.resume) {
    SQ_CHECK(file_exists(paths.last), "--resume: '" << paths.last << "' does not exist (nothing to resume)");
    c = train_config_from_json(read_json_file(paths.config), paths.config);
    c.out = requested.out;
    c.resume = true;
    c.threads = requested.threads;
    c.workers = requested.workers;
    c.device = requested.device;
    c.stop_after = requested.stop_after;
    c.dist_backend = requested.dist_backend;
    c.dist_timeout = requested.dist_timeout;
    SQ_CHECK(c.world_size == dist.world_size(),
             "--resume '" << c.out << "': the run was written by " << c.world_size << " process"
                          << (c.world_size == 1 ? "" : "es") << " (global batch " << c.batch * c.world_size
                          << "); this job has " << dist.world_size()
                          << ": relaunch it with the same number of processes");
  } else {
    c.world_size = dist.world_size();
  }
  check_config(c);
  return c;
}

// What a new run reads before it writes anything, so that a bad input leaves --out as it was.
struct RunInputs {
  Dataset ds;
  std::optional<BitWidthConfig> bits;  // a new run's bit widths (a resumed run's are in last.pt)
  LoadedCheckpoint init;               // --init of a new run
};

RunInputs read_inputs(const TrainConfig& c) {
  RunInputs in;
  in.ds = open_dataset(c.data);
  if (!c.resume) in.bits = BitWidthConfig::load(c.bits, LayerTable::build(c.model));
  if (!c.init.empty() && !c.resume) {
    in.init = load_checkpoint(c.init);
    SQ_CHECK(in.init.meta.model.width_mult == c.model.width_mult && in.init.meta.model.ori_bins == c.model.ori_bins,
             "--init '" << c.init << "' has width " << in.init.meta.model.width_mult << " and "
                        << in.init.meta.model.ori_bins << " ori bins; this run wants width " << c.model.width_mult
                        << " and " << c.model.ori_bins);
  }
  return in;
}

// The run's split: on --resume its split.json; else seeded (or --split-file), written
// with config.json into a fresh run directory by the writing rank.
Split run_split(const TrainConfig& c, const Dataset& ds, const RunPaths& paths, bool writer,
                const Distributed& dist) {
  Split split;
  if (c.resume) {
    split = split_from_json(read_json_file(paths.split), ds, paths.split);
  } else {
    if (writer) prepare_output_dir(c.out, c.force, "run directory");
    split = c.split_file.empty() ? make_split(ds, c.split_seed ? c.split_seed : c.seed)
                                 : split_from_json(read_json_file(c.split_file), ds, c.split_file);
    if (writer) {
      write_json_atomic(paths.config, train_config_to_json(c));
      write_json_atomic(paths.split, split_to_json(split));
    }
  }
  SQ_CHECK(!split.train.empty() && !split.val.empty(),
           "dataset '" << c.data << "': the split has " << split.train.size() << " training and "
                       << split.val.size() << " validation images; both must be non-empty");
  SQ_CHECK(split.train.size() >= static_cast<size_t>(c.batch) * dist.world_size(),
           "dataset '" << c.data << "': " << split.train.size() << " training images are fewer than one global batch ("
                       << dist.world_size() << " processes x --batch " << c.batch << ")");
  return split;
}

// The model a run starts from: last.pt on --resume (bit widths included), else a new
// model at the run's bit widths with --init's weights. `scales_ready`: its activation
// scales need no calibration (Float32, resumed, or copied from --init).
struct StartedModel {
  MobileURSONet model{nullptr};
  LoadedCheckpoint last;  // on --resume
  bool scales_ready = false;
};

StartedModel start_model(const TrainConfig& c, RunInputs& in, const RunPaths& paths) {
  torch::manual_seed(c.seed);
  StartedModel s;
  if (c.resume) s.last = load_checkpoint(paths.last);
  s.model = c.resume ? s.last.model : make_ursonet(c.model, *in.bits);
  s.scales_ready = !s.model->quantized() || c.resume;
  if (!c.init.empty() && !c.resume)
    s.scales_ready = copy_weights(s.model, in.init.model, c.init, QuantizerStates::IfSameBits) || s.scales_ready;
  return s;
}

// On --resume: the optimizer's state, the history and the best epoch from last.pt; returns
// the epoch to start at.
int restore_progress(const TrainConfig& c, const StartedModel& s, const RunPaths& paths, torch::optim::SGD& optimizer,
                     TrainResult& result) {
  if (!c.resume) return 0;
  load_optimizer_state(paths.last, optimizer);
  for (const auto& r : s.last.meta.train_state.at("history")) result.history.push_back(record_from_json(r));
  result.best_epoch = s.last.meta.train_state.value("best_epoch", 0);
  for (const auto& r : result.history)
    if (r.epoch == result.best_epoch) result.best = r.val;
  std::fprintf(stderr, "resuming '%s' after epoch %d of %d\n", c.out.c_str(), s.last.meta.epoch, c.epochs);
  return s.last.meta.epoch;
}

// The loaders of a run: this rank's shard of the shuffled, augmented training batches;
// the whole validation set (the quantizers' health checks) and this rank's share of it
// (the validation metrics, summed over the ranks).
struct RunLoaders {
  DataLoader train, val, val_share;
};

RunLoaders make_loaders(const TrainConfig& c, const Split& split, const Dataset& ds, const Distributed& dist) {
  LoaderOptions train_opts = loader_options(c.model, c.batch, c.workers, c.seed);
  train_opts.shuffle = true;
  train_opts.augment = c.augment;
  train_opts.augment_options = c.augment_options;
  train_opts.drop_last = dist.active() || split.train.size() > static_cast<size_t>(c.batch);
  train_opts.shard = dist.rank();
  train_opts.shards = dist.world_size();
  const LoaderOptions eval_opts = loader_options(c.model, c.batch, c.workers, c.seed);
  return RunLoaders{DataLoader(split.train, ds.camera, train_opts), DataLoader(split.val, ds.camera, eval_opts),
                    DataLoader(share_of(split.val, dist), ds.camera, eval_opts)};
}

// QAT: the activation scales from the first global batches. Every rank calibrates on
// them, so the statistics, hence the scales, are those of one process with the global
// batch; rank 0's are then broadcast.
void calibrate_run(MobileURSONet& model, const TrainConfig& c, const Split& split, const Dataset& ds,
                   RunLoaders& loaders, const torch::Device& device, Distributed& dist, bool writer) {
  const int global_batch = c.batch * dist.world_size();
  DataLoader calib_loader(split.train, ds.camera, loader_options(c.model, global_batch, c.workers, c.seed));
  const int n = calibrate_quantizers(model, calib_loader, c.calib_steps, device, parse_calibration(c.calibration));
  dist.broadcast(model_state(model), 0, "calibrated scale broadcast");
  if (!writer) return;
  std::fprintf(stderr, "calibrated %d activation quantizers over %d batches\n", n,
               std::min<int>(c.calib_steps, calib_loader.batches_per_epoch()));
  check_quantizers(model, loaders.val, device, "after calibration", c.out);
}

// Data parallel: the gradient all-reduce and the sum of the global batch's loss (empty
// in one process). --sync-bn selects the synchronized batch norm's arithmetic in any
// world: in one process it is the reference an N-process run reproduces (torch's kernel
// rounds differently).
struct DataParallel {
  std::unique_ptr<GradientReducer> reducer;
  CrossProcessSum global_sum;
};

DataParallel set_up_data_parallel(MobileURSONet& model, const TrainConfig& c, Distributed& dist) {
  DataParallel dp;
  if (dist.active()) {
    dp.reducer = std::make_unique<GradientReducer>(dist, model->parameters(true));
    dp.global_sum = [&dist](const torch::Tensor& t) { return dist.differentiable_sum(t); };
  }
  const CrossProcessSum one_process = [](const torch::Tensor& t) { return t; };
  if (c.sync_bn) set_batch_norm_sync(*model, dp.global_sum ? dp.global_sum : one_process);
  return dp;
}

// The training half of an epoch: the loss summed over its steps and the step count (this
// rank's). A loss that is not finite throws TrainingDiverged.
struct EpochLoss {
  double sum = 0;
  int64_t steps = 0;
};

EpochLoss train_epoch(MobileURSONet& model, const TrainConfig& c, int epoch, RunLoaders& loaders,
                      const OrientationBins& bins, torch::optim::SGD& optimizer, DataParallel& dp,
                      const torch::Device& device, Distributed& dist, Progress* progress, const RunPaths& paths) {
  const double lr = learning_rate_at(c, epoch);
  for (auto& group : optimizer.param_groups()) static_cast<torch::optim::SGDOptions&>(group.options()).lr(lr);
  // Rank 0 draws dropout from the stream the checkpoint saves; the other ranks from
  // their own, reseeded each epoch so that a resumed job draws what it would have.
  if (dist.rank() > 0) torch::manual_seed(c.seed + 7919ULL * dist.rank() + 1000003ULL * epoch);
  model->train();
  loaders.train.start_epoch(epoch);
  EpochLoss loss_total;
  Batch b;
  while (loaders.train.next(b)) {
    // DDP's broadcast_buffers: rank 0's batch norm statistics (identical with --sync-bn).
    if (dist.active() && !c.sync_bn) dist.broadcast(model->buffers(true), 0, "buffer broadcast");
    auto [logits, pos] = model->forward(b.images.to(device));
    auto labels = bins.soft_labels(b.q).to(device);
    PoseLoss loss = pose_loss(logits, labels, pos, b.t.to(device), c.beta, bins.usable_indices(), dp.global_sum);
    const double v = loss.total.item<double>();
    if (!std::isfinite(v)) {
      std::ostringstream what;
      what << "training loss is " << v << " at epoch " << epoch + 1 << ", step " << loss_total.steps + 1
           << " (batch starting with '" << b.filenames.front() << "'); "
           << kept_state(file_exists(paths.last) ? paths.last : "") << " (lower --lr or check the data)";
      throw TrainingDiverged(what.str(), epoch + 1, "loss");
    }
    optimizer.zero_grad();
    loss.total.backward();
    if (dp.reducer) dp.reducer->finish();
    optimizer.step();
    loss_total.sum += v;
    ++loss_total.steps;
    if (progress) {
      char extra[64];
      std::snprintf(extra, sizeof extra, "loss %.4f", loss_total.sum / loss_total.steps);
      progress->update(b.images.size(0) * dist.world_size(), extra);
    }
  }
  return loss_total;
}

// last.pt (and best.pt when the epoch is the best) with the history so far, and metrics.csv.
void save_epoch(MobileURSONet& model, const TrainConfig& c, int epoch, const TrainResult& result, bool is_best,
                torch::optim::SGD& optimizer, const RunPaths& paths) {
  CheckpointMeta meta;
  meta.model = c.model;
  meta.bits = model_bits(*model).to_json();
  meta.epoch = epoch + 1;
  nlohmann::json history = nlohmann::json::array();
  for (const auto& r : result.history) history.push_back(metrics_record(r));
  meta.train_state = {{"history", history},
                      {"best_epoch", result.best_epoch},
                      {"split_seed", c.split_seed ? c.split_seed : c.seed},
                      {"world_size", c.world_size}};
  write_metrics_csv(paths.metrics, result.history);
  save_checkpoint(paths.last, model, meta, &optimizer);
  if (is_best) copy_file_atomic(paths.last, paths.best);
}

TrainResult train_once(const TrainConfig& requested) {
  Distributed& dist = Distributed::instance({requested.dist_backend, requested.dist_timeout}, requested.device);
  const bool writer = dist.rank() == 0;  // rank 0 alone writes the run directory
  // The ranks on one node (torchrun --nproc_per_node, srun tasks) share its CPUs, with
  // the other jobs' processes the caller counted (sweep shards).
  const int sharers = dist.env().local_world_size * std::max(1, requested.cpu_sharers);
  const ThreadChoice threads = set_threads(requested.threads, sharers);
  const RunPaths paths(requested.out);
  TrainConfig c = run_config(requested, paths, dist);
  // One GPU per process: "cuda" under torchrun / srun means this rank's local GPU.
  const torch::Device device =
      parse_device(dist.active() && c.device == "cuda" ? "cuda:" + std::to_string(dist.env().local_rank) : c.device);

  RunInputs inputs = read_inputs(c);
  const Split split = run_split(c, inputs.ds, paths, writer, dist);
  c.lr *= fault_lr_factor(c.out);  // after config.json: it records the run's own learning rate

  StartedModel started = start_model(c, inputs, paths);
  MobileURSONet model = started.model;
  model->to(device);
  // DDP's start: every rank holds rank 0's parameters and buffers.
  dist.broadcast(model_state(model), 0, "parameter broadcast");
  auto optimizer_ptr = make_optimizer(model, c);
  torch::optim::SGD& optimizer = *optimizer_ptr;
  TrainResult result;
  const int start_epoch = restore_progress(c, started, paths, optimizer, result);

  c.workers = choose_workers(c.workers, sharers);
  if (writer) std::fprintf(stderr, "threads: %s, loader workers %d\n", describe(threads).c_str(), c.workers);
  const OrientationBins bins(c.model.ori_bins, c.ori_smooth);
  RunLoaders loaders = make_loaders(c, split, inputs.ds, dist);
  if (!started.scales_ready && c.calib_steps > 0)
    calibrate_run(model, c, split, inputs.ds, loaders, device, dist, writer);
  DataParallel dp = set_up_data_parallel(model, c, dist);

  const int last_epoch = c.stop_after > 0 ? std::min(c.epochs, c.stop_after) : c.epochs;
  for (int epoch = start_epoch; epoch < last_epoch; ++epoch) {
    const auto t0 = std::chrono::steady_clock::now();
    std::unique_ptr<Progress> progress;
    if (writer)
      progress = std::make_unique<Progress>("epoch " + std::to_string(epoch + 1) + "/" + std::to_string(c.epochs),
                                            loaders.train.batches_per_epoch() * c.batch * dist.world_size(), "img");
    const double wait_before = dp.reducer ? dp.reducer->wait_seconds() : 0.0;
    const EpochLoss loss = train_epoch(model, c, epoch, loaders, bins, optimizer, dp, device, dist, progress.get(), paths);
    const double train_seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();

    EpochRecord rec;
    rec.epoch = epoch + 1;
    rec.lr = learning_rate_at(c, epoch);
    const auto loss_sums = dist.all_reduce_sum({loss.sum, static_cast<double>(loss.steps)}, "training loss sum");
    rec.train_loss = loss_sums[1] > 0 ? loss_sums[0] / loss_sums[1] : 0.0;
    rec.val = MetricsAccumulator::from_sums(
                  dist.all_reduce_sum(accumulate_metrics(model, loaders.val_share, bins, device).sums(),
                                      "validation metric sums"))
                  .result();
    rec.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    result.images_per_second = train_seconds > 0 ? loss.steps * c.batch * dist.world_size() / train_seconds : 0.0;
    if (dp.reducer && loss.steps > 0) {
      result.allreduce_bytes_per_step = dp.reducer->bytes_per_step();
      result.allreduce_buckets = dp.reducer->buckets();
      result.allreduce_wait_ms_per_step = 1000.0 * (dp.reducer->wait_seconds() - wait_before) / loss.steps;
    }
    result.history.push_back(rec);
    if (dist.active()) check_ranks_agree(model, dist, "epoch " + std::to_string(rec.epoch));
    check_trainable_state(model, rec.epoch, file_exists(paths.last) ? paths.last : "");
    const bool is_best = result.best_epoch == 0 || rec.val.esa_score < result.best.esa_score;
    if (is_best) {
      result.best_epoch = rec.epoch;
      result.best = rec.val;
    }
    if (!writer) continue;
    char extra[160];
    std::snprintf(extra, sizeof extra, "loss %.4f | val ESA %.4f e_q %.2f deg e_t %.3f m", rec.train_loss,
                  rec.val.esa_score, rec.val.e_q_deg, rec.val.e_t_m);
    progress->finish(extra);
    if (dp.reducer)
      std::fprintf(stderr, "data parallel: %d ranks, %.1f img/s, %.2f MB of gradients in %d buckets per step, "
                   "%.1f ms per step waiting for the all-reduce after the backward\n",
                   dist.world_size(), result.images_per_second, result.allreduce_bytes_per_step / 1e6,
                   result.allreduce_buckets, result.allreduce_wait_ms_per_step);
    check_quantizers(model, loaders.val, device, "after epoch " + std::to_string(rec.epoch), c.out);
    save_epoch(model, c, epoch, result, is_best, optimizer, paths);
  }
  dist.barrier("end of training");  // rank 0's last checkpoint is on disk when any rank returns
  return result;
}

// RUN/retries.json: one record per restart after a divergence.
nlohmann::json read_retries(const std::string& path) {
  return file_exists(path) ? read_json_file(path) : nlohmann::json::array();
}

}  // namespace

TrainResult train(const TrainConfig& c) {
  SQ_CHECK(c.retries >= 0 && c.retries <= 10, "--retries " << c.retries << " is outside 0..10");
  SQ_CHECK(c.retry_lr_factor > 0 && c.retry_lr_factor < 1,
           "--retry-lr-factor " << c.retry_lr_factor << " is outside (0, 1)");
  Distributed& dist = Distributed::instance({c.dist_backend, c.dist_timeout}, c.device);
  const std::string retries_path = join_path(c.out, "retries.json");
  // A run started over (--force) starts with no retries; --resume keeps their count.
  if (!c.resume && c.force && dist.rank() == 0 && file_exists(retries_path)) fs::remove(retries_path);
  TrainConfig attempt = c;
  for (;;) {
    try {
      return train_once(attempt);
    } catch (const TrainingDiverged& d) {
      nlohmann::json retries = read_retries(retries_path);
      const int done = static_cast<int>(retries.size());
      if (done >= c.retries)
        throw TrainingDiverged(done == 0 ? std::string(d.what())
                                         : std::string(d.what()) + " (after " + std::to_string(done) +
                                               " restarts at lower learning rates: '" + retries_path + "')",
                               d.epoch(), d.tensor(), done);
      // From the last good state: last.pt (the run's own config, its lr lowered), or
      // the start when no epoch finished.
      const std::string config_path = join_path(c.out, "config.json"), last = join_path(c.out, "last.pt");
      const bool from_last = file_exists(last) && file_exists(config_path);
      TrainConfig lowered = from_last ? train_config_from_json(read_json_file(config_path), config_path) : attempt;
      const double lr_before = lowered.lr;
      lowered.lr *= c.retry_lr_factor;
      const std::string restart =
          from_last ? "last.pt (epoch " + std::to_string(read_checkpoint_meta(last).epoch) + ")" : "the start";
      if (dist.rank() == 0) {
        retries.push_back({{"epoch", d.epoch()},
                           {"tensor", d.tensor()},
                           {"message", d.what()},
                           {"lr_before", lr_before},
                           {"lr_after", lowered.lr},
                           {"restart", restart}});
        if (from_last) write_json_atomic(config_path, train_config_to_json(lowered));
        write_json_atomic(retries_path, retries);
        std::fprintf(stderr, "diverged: %s\nretry %d of %d: from %s at lr %g (was %g)\n", d.what(), done + 1,
                     c.retries, restart.c_str(), lowered.lr, lr_before);
      }
      dist.barrier("divergence retry");
      attempt.lr = lowered.lr;
      attempt.resume = from_last;
      attempt.force = !from_last;
    }
  }
}

}  // namespace sq
