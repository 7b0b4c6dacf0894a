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

#include "quant/exact_backbone.h"
#include "quant/quant_backbone.h"
#include "quant/quantized_ursonet.h"
#include "train/checkpoint.h"
#include "train/divergence.h"
#include "train/distributed.h"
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

torch::Device parse_device(const std::string& name) {
  torch::Device d(torch::kCPU);
  try {
    d = torch::Device(name);
  } catch (const c10::Error&) {
    SQ_FAIL("--device '" << name << "' is not a device; allowed: cpu, cuda, cuda:N");
  }
  SQ_CHECK(!d.is_cuda() || torch::cuda::is_available(),
           "--device " << name << ": this libtorch build has no usable CUDA device"
                       << " (build against an official CUDA libtorch with -DCMAKE_PREFIX_PATH=...)");
  return d;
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

Pose pose_from_row(const torch::Tensor& q, const torch::Tensor& t, int64_t i) {
  auto qa = q[i].to(torch::kFloat64).contiguous();
  auto ta = t[i].to(torch::kFloat64).contiguous();
  const double* qp = qa.data_ptr<double>();
  const double* tp = ta.data_ptr<double>();
  Pose p;
  p.q = Eigen::Quaterniond(qp[0], qp[1], qp[2], qp[3]);
  p.t = Eigen::Vector3d(tp[0], tp[1], tp[2]);
  return p;
}


bool copy_weights(MobileURSONet& dst, MobileURSONet& src, const std::string& src_path, QuantizerStates which) {
  torch::NoGradGuard g;
  const bool same_bits = model_bits(*dst).to_json() == model_bits(*src).to_json();
  const bool with_quantizers =
      dst->quantized() && src->quantized() && (which == QuantizerStates::Always || same_bits);
  auto copy = [&](torch::OrderedDict<std::string, torch::Tensor> to,
                  const torch::OrderedDict<std::string, torch::Tensor>& from) {
    for (auto& t : to) {
      if (is_quantizer_state(t.key()) && !with_quantizers) continue;
      const auto* s = from.find(t.key());
      SQ_CHECK(s != nullptr, "--init '" << src_path << "' has no '" << t.key() << "'");
      SQ_CHECK(s->sizes() == t.value().sizes(), "--init '" << src_path << "': '" << t.key() << "' has shape "
                                                           << s->sizes() << ", the model wants " << t.value().sizes());
      t.value().copy_(*s);
    }
  };
  copy(dst->named_parameters(true), src->named_parameters(true));
  copy(dst->named_buffers(true), src->named_buffers(true));
  return with_quantizers;
}

// ---------------------------------------------------------------- evaluation

namespace {

MetricsAccumulator accumulate_metrics(MobileURSONet& model, DataLoader& loader, const OrientationBins& bins,
                                      const torch::Device& device, std::vector<Prediction>* predictions,
                                      const BackboneFn& backbone) {
  torch::NoGradGuard no_grad;
  model->eval();
  // A quantized model is evaluated by its one exact definition, never by the fake-quant
  // forward (quant/exact_backbone.h): what the integer graph and the FPGA compute.
  std::unique_ptr<ExactBackbone> exact;
  if (!backbone && model->quantized()) exact = std::make_unique<ExactBackbone>(*model);
  MetricsAccumulator acc;
  loader.start_epoch(0);
  Batch b;
  while (loader.next(b)) {
    const auto images = b.images.to(device);
    auto [logits, pos] =
        model->heads(backbone ? backbone(images) : exact ? exact->features(images) : model->backbone(images));
    auto q_pred = bins.decode(logits.to(torch::kCPU));
    auto t_pred = pos.to(torch::kCPU);
    for (int64_t i = 0; i < q_pred.size(0); ++i) {
      Pose pred = pose_from_row(q_pred, t_pred, i);
      if (predictions) predictions->push_back({b.filenames[i], pred});
      // Unlabeled rows carry a zero quaternion; they are predicted, not scored.
      if (b.q[i].abs().sum().item<double>() > 0) acc.add(pred, pose_from_row(b.q, b.t, i));
    }
  }
  return acc;
}

}  // namespace

PoseMetrics evaluate_checkpoint(const std::string& path, const std::vector<Sample>& samples, const Camera& camera,
                                const CheckpointEvalOptions& how, std::vector<Prediction>* predictions,
                                const BackboneFn& backbone) {
  LoadedCheckpoint loaded = load_checkpoint(path);
  LoaderOptions lo;
  lo.batch_size = how.batch;
  lo.image_size = ImageSize{loaded.meta.model.image_h, loaded.meta.model.image_w};
  lo.workers = how.workers;
  DataLoader loader(samples, camera, lo);
  const torch::Device device = parse_device(how.device);
  loaded.model->to(device);
  return evaluate(loaded.model, loader, OrientationBins(loaded.meta.model.ori_bins), device, predictions, backbone);
}

PoseMetrics evaluate(MobileURSONet& model, DataLoader& loader, const OrientationBins& bins,
                     const torch::Device& device, std::vector<Prediction>* predictions, const BackboneFn& backbone) {
  return accumulate_metrics(model, loader, bins, device, predictions, backbone).result();
}

int calibrate_quantizers(MobileURSONet& model, DataLoader& loader, int steps, const torch::Device& device,
                         Calibration how) {
  torch::NoGradGuard no_grad;
  // Training mode: the scales must fit what the quantizers see while training (batch
  // statistics), not the running statistics, which lag behind in a short float run and
  // would leave most activations clipped (and batch norm dividing by tiny variances).
  // The running statistics themselves are restored afterwards.
  std::vector<torch::Tensor> saved;
  for (const auto& b : model->buffers(true)) saved.push_back(b.clone());
  model->train();
  start_calibration(*model, how);
  loader.start_epoch(0);
  Batch b;
  for (int i = 0; i < steps && loader.next(b); ++i) model->forward(b.images.to(device));
  const int n = finish_calibration(*model);
  auto buffers = model->buffers(true);
  for (size_t i = 0; i < buffers.size(); ++i) buffers[i].copy_(saved[i]);
  return n;
}

ConstantPredictor fit_constant_predictor(const std::vector<Sample>& train) {
  SQ_CHECK(!train.empty(), "constant predictor: no training samples");
  ConstantPredictor p;
  p.pose.t.setZero();
  for (const auto& s : train) p.pose.t += s.pose.t;
  p.pose.t /= static_cast<double>(train.size());
  // Best training attitude under the mean geodesic error (subsampled for big sets).
  const size_t nc = std::min<size_t>(train.size(), 600), ne = std::min<size_t>(train.size(), 4000);
  double best = 1e300;
  for (size_t ci = 0; ci < nc; ++ci) {
    const auto& cand = train[ci * train.size() / nc].pose.q;
    double sum = 0;
    for (size_t ei = 0; ei < ne; ++ei) sum += quat_angle(cand, train[ei * train.size() / ne].pose.q);
    if (sum < best) {
      best = sum;
      p.pose.q = cand;
    }
  }
  return p;
}

PoseMetrics evaluate_constant(const ConstantPredictor& p, const std::vector<Sample>& samples) {
  MetricsAccumulator acc;
  for (const auto& s : samples)
    if (s.has_label) acc.add(p.pose, s.pose);
  return acc.result();
}

std::vector<Sample> samples_for_split(const Dataset& ds, const std::string& checkpoint_path,
                                      const std::string& split) {
  if (split == "test") return ds.test;
  if (split == "real_test") return ds.real_test;
  SQ_CHECK(split == "val" || split == "train", "--split '" << split << "': allowed: val, train, test, real_test");
  const std::string split_json = (fs::path(checkpoint_path).parent_path() / "split.json").string();
  Split s = file_exists(split_json) ? split_from_json(read_json_file(split_json), ds, split_json) : make_split(ds);
  return split == "val" ? s.val : s.train;
}

// ---------------------------------------------------------------- training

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

TrainResult train_once(const TrainConfig& requested) {
  Distributed& dist = Distributed::instance({requested.dist_backend, requested.dist_timeout}, requested.device);
  const bool writer = dist.rank() == 0;  // rank 0 alone writes the run directory
  // The ranks on one node (torchrun --nproc_per_node, srun tasks) share its CPUs, with
  // the other jobs' processes the caller counted (sweep shards).
  const int sharers = dist.env().local_world_size * std::max(1, requested.cpu_sharers);
  const ThreadChoice threads = set_threads(requested.threads, sharers);
  TrainConfig c = requested;
  const std::string config_path = join_path(c.out, "config.json");
  const std::string split_path = join_path(c.out, "split.json");
  const std::string last_path = join_path(c.out, "last.pt");
  const std::string best_path = join_path(c.out, "best.pt");

  if (c.resume) {
    SQ_CHECK(file_exists(last_path), "--resume: '" << last_path << "' does not exist (nothing to resume)");
    // The run's own config wins; only how it runs (threads, device, stop) comes from the flags.
    c = train_config_from_json(read_json_file(config_path), config_path);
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
  // One GPU per process: "cuda" under torchrun / srun means this rank's local GPU.
  const torch::Device device =
      parse_device(dist.active() && c.device == "cuda" ? "cuda:" + std::to_string(dist.env().local_rank) : c.device);

  const Dataset ds = open_dataset(c.data);
  // Every input is read before anything is written, so a bad one leaves --out as it was.
  std::optional<BitWidthConfig> bits;
  if (!c.resume) bits = BitWidthConfig::load(c.bits, LayerTable::build(c.model));
  LoadedCheckpoint init;
  if (!c.init.empty() && !c.resume) {
    init = load_checkpoint(c.init);
    SQ_CHECK(init.meta.model.width_mult == c.model.width_mult && init.meta.model.ori_bins == c.model.ori_bins,
             "--init '" << c.init << "' has width " << init.meta.model.width_mult << " and " << init.meta.model.ori_bins
                        << " ori bins; this run wants width " << c.model.width_mult << " and "
                        << c.model.ori_bins);
  }
  Split split;
  if (c.resume) {
    split = split_from_json(read_json_file(split_path), ds, split_path);
  } else {
    if (writer) prepare_output_dir(c.out, c.force, "run directory");
    split = c.split_file.empty() ? make_split(ds, c.split_seed ? c.split_seed : c.seed)
                                 : split_from_json(read_json_file(c.split_file), ds, c.split_file);
    if (writer) {
      write_json_atomic(config_path, train_config_to_json(c));
      write_json_atomic(split_path, split_to_json(split));
    }
  }
  c.lr *= fault_lr_factor(c.out);  // after config.json: it records the run's own learning rate
  SQ_CHECK(!split.train.empty() && !split.val.empty(),
           "dataset '" << c.data << "': the split has " << split.train.size() << " training and "
                       << split.val.size() << " validation images; both must be non-empty");
  SQ_CHECK(split.train.size() >= static_cast<size_t>(c.batch) * dist.world_size(),
           "dataset '" << c.data << "': " << split.train.size() << " training images are fewer than one global batch ("
                       << dist.world_size() << " processes x --batch " << c.batch << ")");

  torch::manual_seed(c.seed);
  // On --resume the model (bit widths included) comes from last.pt.
  LoadedCheckpoint last;
  if (c.resume) last = load_checkpoint(last_path);
  MobileURSONet model = c.resume ? last.model : make_ursonet(c.model, *bits);
  bool scales_ready = !model->quantized() || c.resume;
  if (!c.init.empty() && !c.resume) {
    scales_ready = copy_weights(model, init.model, c.init, QuantizerStates::IfSameBits) || scales_ready;
  }
  model->to(device);
  // DDP's start: every rank holds rank 0's parameters and buffers.
  dist.broadcast(model_state(model), 0, "parameter broadcast");

  auto optimizer_ptr = make_optimizer(model, c);
  torch::optim::SGD& optimizer = *optimizer_ptr;
  TrainResult result;
  int start_epoch = 0;
  if (c.resume) {
    load_optimizer_state(last_path, optimizer);
    start_epoch = last.meta.epoch;
    for (const auto& r : last.meta.train_state.at("history")) result.history.push_back(record_from_json(r));
    result.best_epoch = last.meta.train_state.value("best_epoch", 0);
    for (const auto& r : result.history)
      if (r.epoch == result.best_epoch) result.best = r.val;
    std::fprintf(stderr, "resuming '%s' after epoch %d of %d\n", c.out.c_str(), start_epoch, c.epochs);
  }

  c.workers = choose_workers(c.workers, sharers);
  if (writer)
    std::fprintf(stderr, "threads: %s, loader workers %d\n", describe(threads).c_str(), c.workers);

  OrientationBins bins(c.model.ori_bins, c.ori_smooth);
  LoaderOptions train_opts = loader_options(c.model, c.batch, c.workers, c.seed);
  train_opts.shuffle = true;
  train_opts.augment = c.augment;
  train_opts.augment_options = c.augment_options;
  train_opts.drop_last = dist.active() || split.train.size() > static_cast<size_t>(c.batch);
  train_opts.shard = dist.rank();
  train_opts.shards = dist.world_size();
  DataLoader train_loader(split.train, ds.camera, train_opts);
  DataLoader val_loader(split.val, ds.camera, loader_options(c.model, c.batch, c.workers, c.seed));
  DataLoader val_share(share_of(split.val, dist), ds.camera, loader_options(c.model, c.batch, c.workers, c.seed));
  if (!scales_ready && c.calib_steps > 0) {
    // Every rank calibrates on the global batches, so the statistics, hence the scales,
    // are those of one process with the global batch; rank 0's are then broadcast.
    const int global_batch = c.batch * dist.world_size();
    DataLoader calib_loader(split.train, ds.camera, loader_options(c.model, global_batch, c.workers, c.seed));
    const int n = calibrate_quantizers(model, calib_loader, c.calib_steps, device, parse_calibration(c.calibration));
    dist.broadcast(model_state(model), 0, "calibrated scale broadcast");
    if (writer) {
      std::fprintf(stderr, "calibrated %d activation quantizers over %d batches\n", n,
                   std::min<int>(c.calib_steps, calib_loader.batches_per_epoch()));
      check_quantizers(model, val_loader, device, "after calibration", c.out);
    }
  }
  // Data parallel: the gradient all-reduce and the loss of the global batch.
  std::unique_ptr<GradientReducer> reducer;
  CrossProcessSum global_sum;
  if (dist.active()) {
    reducer = std::make_unique<GradientReducer>(dist, model->parameters(true));
    global_sum = [&dist](const torch::Tensor& t) { return dist.differentiable_sum(t); };
  }
  // --sync-bn selects the synchronized batch norm's arithmetic in any world: in one process
  // it is the reference an N-process run reproduces (torch's kernel rounds differently).
  const CrossProcessSum one_process = [](const torch::Tensor& t) { return t; };
  if (c.sync_bn) set_batch_norm_sync(*model, global_sum ? global_sum : one_process);

  const int last_epoch = c.stop_after > 0 ? std::min(c.epochs, c.stop_after) : c.epochs;
  for (int epoch = start_epoch; epoch < last_epoch; ++epoch) {
    const auto t0 = std::chrono::steady_clock::now();
    const double lr = learning_rate_at(c, epoch);
    for (auto& group : optimizer.param_groups()) static_cast<torch::optim::SGDOptions&>(group.options()).lr(lr);

    // Rank 0 draws dropout from the stream the checkpoint saves; the other ranks from
    // their own, reseeded each epoch so that a resumed job draws what it would have.
    if (dist.rank() > 0) torch::manual_seed(c.seed + 7919ULL * dist.rank() + 1000003ULL * epoch);
    model->train();
    train_loader.start_epoch(epoch);
    std::unique_ptr<Progress> progress;
    if (writer)
      progress = std::make_unique<Progress>("epoch " + std::to_string(epoch + 1) + "/" + std::to_string(c.epochs),
                                            train_loader.batches_per_epoch() * c.batch * dist.world_size(), "img");
    double loss_sum = 0;
    int64_t steps = 0;
    const double wait_before = reducer ? reducer->wait_seconds() : 0.0;
    Batch b;
    while (train_loader.next(b)) {
      // DDP's broadcast_buffers: rank 0's batch norm statistics (identical with --sync-bn).
      if (dist.active() && !c.sync_bn) dist.broadcast(model->buffers(true), 0, "buffer broadcast");
      auto [logits, pos] = model->forward(b.images.to(device));
      auto labels = bins.soft_labels(b.q).to(device);
      PoseLoss loss =
          pose_loss(logits, labels, pos, b.t.to(device), c.beta, bins.usable_indices(), global_sum);
      const double v = loss.total.item<double>();
      if (!std::isfinite(v)) {
        std::ostringstream what;
        what << "training loss is " << v << " at epoch " << epoch + 1 << ", step " << steps + 1
             << " (batch starting with '" << b.filenames.front() << "'); "
             << kept_state(file_exists(last_path) ? last_path : "") << " (lower --lr or check the data)";
        throw TrainingDiverged(what.str(), epoch + 1, "loss");
      }
      optimizer.zero_grad();
      loss.total.backward();
      if (reducer) reducer->finish();
      optimizer.step();
      loss_sum += v;
      ++steps;
      if (progress) {
        char extra[64];
        std::snprintf(extra, sizeof extra, "loss %.4f", loss_sum / steps);
        progress->update(b.images.size(0) * dist.world_size(), extra);
      }
    }
    const double train_seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    EpochRecord rec;
    rec.epoch = epoch + 1;
    rec.lr = lr;
    const auto loss_sums = dist.all_reduce_sum({loss_sum, static_cast<double>(steps)}, "training loss sum");
    rec.train_loss = loss_sums[1] > 0 ? loss_sums[0] / loss_sums[1] : 0.0;
    rec.val = MetricsAccumulator::from_sums(
                  dist.all_reduce_sum(accumulate_metrics(model, val_share, bins, device, nullptr, {}).sums(),
                                      "validation metric sums"))
                  .result();
    rec.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    result.images_per_second = train_seconds > 0 ? steps * c.batch * dist.world_size() / train_seconds : 0.0;
    if (reducer && steps > 0) {
      result.allreduce_bytes_per_step = reducer->bytes_per_step();
      result.allreduce_buckets = reducer->buckets();
      result.allreduce_wait_ms_per_step = 1000.0 * (reducer->wait_seconds() - wait_before) / steps;
    }
    result.history.push_back(rec);
    if (dist.active()) check_ranks_agree(model, dist, "epoch " + std::to_string(rec.epoch));
    check_trainable_state(model, rec.epoch, file_exists(last_path) ? last_path : "");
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
    if (reducer)
      std::fprintf(stderr, "data parallel: %d ranks, %.1f img/s, %.2f MB of gradients in %d buckets per step, "
                   "%.1f ms per step waiting for the all-reduce after the backward\n",
                   dist.world_size(), result.images_per_second, result.allreduce_bytes_per_step / 1e6,
                   result.allreduce_buckets, result.allreduce_wait_ms_per_step);
    check_quantizers(model, val_loader, device, "after epoch " + std::to_string(rec.epoch), c.out);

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
    write_metrics_csv(join_path(c.out, "metrics.csv"), result.history);
    save_checkpoint(last_path, model, meta, &optimizer);
    if (is_best) copy_file_atomic(last_path, best_path);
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
