#include <cstdio>
#include <cstring>

#include "cli_common.h"
#include "commands.h"
#include "data/preprocess.h"
#include "sensitivity/plot.h"
#include "sensitivity/sweep.h"
#include "train/distributed.h"
#include "util/fs.h"

namespace sq::cli {

namespace {

int run(int argc, char** argv) {
  cxxopts::Options o("spacequant sensitivity run",
                     "Layer sweep: the base config with one layer probed, QAT fine-tuned from --init, per layer;\n"
                     "plus one baseline run. One JSON line per finished run in OUT/results.jsonl; restarts skip them.");
  o.add_options()
    ("out", "sweep directory (shared by all shards)", cxxopts::value<std::string>())
    ("method", "qat (probe + QAT, the paper's), ptq (probe + batch-norm re-estimation, no training), ptq-raw (the "
               "probe alone, batch norm as trained), hessian "
               "(HAWQ-V2 trace x quantization error) or hessian-int8 (the trace on the int8 QAT model x the error "
               "batch norm cannot absorb)", cxxopts::value<std::string>()->default_value("qat"))
    ("probe", "weight:B (1 = binarized) or act:B; several, e.g. weight:1,2,4 (every layer at each: per-bit probes)",
     cxxopts::value<std::string>()->default_value("weight:1"))
    ("repeat", "R > 0: measure the layers again with seed + R (hessian: other batches and vectors), the test-retest "
               "that merge reports as the method's reliability", cxxopts::value<int>()->default_value("0"))
    ("baseline-repeats", "baseline runs with seeds seed, seed+1, ...: their spread is the noise",
     cxxopts::value<int>()->default_value("2"))
    ("ptq-images", "ptq: batch-norm re-estimation images (none: --method ptq-raw)",
     cxxopts::value<int>()->default_value("256"))
    ("hessian-samples", "hessian: Hutchinson samples (one batch and Rademacher vector each)",
     cxxopts::value<int>()->default_value("32"))
    ("base", "base bit-width config", cxxopts::value<std::string>()->default_value("int8"))
    ("layers", "layer indices, e.g. 0-51 or 0,3,7-9, or 'roles' (first, last, and expand/depthwise/projection "
               "early, midway, late)", cxxopts::value<std::string>()->default_value("0-51"))
    ("shard", "i/n: every n-th selected layer from i (SLURM array)", cxxopts::value<std::string>()->default_value("0/1"))
    ("keep-checkpoints", "keep each run's last.pt / best.pt");
  add_qat_run_options(o, "0.35,0.75");
  cxxopts::ParseResult r;
  if (!parse_or_help(o, argc, argv, r)) return 0;
  require(r, "out");
  SweepConfig c;
  TrainConfig& t = c.train;
  read_qat_run_options(r, t);
  c.out = r["out"].as<std::string>();
  c.init = t.init;
  c.probes = parse_probe_list(r["probe"].as<std::string>());
  c.repeat = r["repeat"].as<int>();
  c.method = parse_sweep_method(r["method"].as<std::string>());
  c.baseline_repeats = r["baseline-repeats"].as<int>();
  c.ptq_images = r["ptq-images"].as<int>();
  c.hessian_samples = r["hessian-samples"].as<int>();
  c.base = r["base"].as<std::string>();
  c.layers = parse_layer_list(r["layers"].as<std::string>(), 52);
  parse_shard(r["shard"].as<std::string>(), &c.shard_index, &c.shard_count);
  c.keep_checkpoints = r.count("keep-checkpoints") > 0;
  const SweepSummary s = run_sweep(c);
  if (Distributed::instance().rank() == 0)
    std::printf("sensitivity: %d runs done now, %d already there; %zu rows in %s%s\n", s.ran, s.skipped, s.rows.size(),
              results_path(c.out).c_str(),
              s.diverged ? ("; " + std::to_string(s.diverged) + " diverged (diverged.jsonl)").c_str() : "");
  return 0;
}

std::string dir_argument(const char* what, int argc, char** argv, cxxopts::Options& o, cxxopts::ParseResult& r) {
  o.add_options()("dir", "sweep directory", cxxopts::value<std::string>())
    ("top-k", "report.md: Spearman@top-k over the union of two rankings' top k layers",
     cxxopts::value<int>()->default_value(std::to_string(kDefaultTopK)));
  o.parse_positional({"dir"});
  if (!parse_or_help(o, argc, argv, r)) return "";
  require(r, "dir");
  const std::string dir = r["dir"].as<std::string>();
  SQ_CHECK(file_exists(results_path(dir)), "sensitivity " << what << ": '" << results_path(dir) << "' does not exist");
  return dir;
}

int top_k(const cxxopts::ParseResult& r) {
  const int k = r["top-k"].as<int>();
  SQ_CHECK(k >= 3, "--top-k " << k << ": at least 3 (a rank correlation needs three layers)");
  return k;
}

int merge(int argc, char** argv) {
  cxxopts::Options o("spacequant sensitivity merge", "Write DIR/results.csv (and DIR/report.md) from DIR/results.jsonl.");
  cxxopts::ParseResult r;
  const std::string dir = dir_argument("merge", argc, argv, o, r);
  if (dir.empty()) return 0;
  const auto rows = read_sweep_results(dir);
  write_sweep_csv(join_path(dir, "results.csv"), rows);
  write_sweep_report(join_path(dir, "report.md"), rows, top_k(r), read_diverged_runs(dir));
  std::printf("wrote %zu rows to %s and the ranking to %s\n", rows.size(), join_path(dir, "results.csv").c_str(),
              join_path(dir, "report.md").c_str());
  return 0;
}

int plot(int argc, char** argv) {
  cxxopts::Options o("spacequant sensitivity plot",
                     "PNG figures of a sweep (ESA vs layer index, vs params, vs MACs) and DIR/report.md.");
  cxxopts::ParseResult r;
  const std::string dir = dir_argument("plot", argc, argv, o, r);
  if (dir.empty()) return 0;
  const auto rows = read_sweep_results(dir);
  for (const auto& p : plot_sweep(dir, rows)) std::printf("wrote %s\n", p.c_str());
  write_sweep_report(join_path(dir, "report.md"), rows, top_k(r), read_diverged_runs(dir));
  std::printf("wrote %s\n", join_path(dir, "report.md").c_str());
  return 0;
}

}  // namespace

int sensitivity(int argc, char** argv) {
  const char* usage = "usage: spacequant sensitivity run|merge|plot [options]   (--help on each)\n";
  if (argc < 2) {
    std::fputs(usage, stderr);
    return 2;
  }
  const std::string sub = argv[1];
  if (sub == "run") return run(argc - 1, argv + 1);
  if (sub == "merge") return merge(argc - 1, argv + 1);
  if (sub == "plot") return plot(argc - 1, argv + 1);
  if (sub == "--help" || sub == "-h") {
    std::fputs(usage, stdout);
    return 0;
  }
  SQ_FAIL("sensitivity: unknown sub-command '" << sub << "'; allowed: run, merge, plot");
}

}  // namespace sq::cli
