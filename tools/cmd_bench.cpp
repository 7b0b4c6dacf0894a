#include <cstdio>
#include <nlohmann/json.hpp>

#include "benchmark/bench.h"
#include "cli_common.h"
#include "commands.h"
#include "data/preprocess.h"
#include "train/distributed.h"

namespace sq::cli {

int bench(int argc, char** argv) {
  cxxopts::Options o("spacequant bench", "spacequant bench train-step|infer|loader|allreduce|seu [options]: prints one JSON line\n"
                    "(allreduce: one step's gradient all-reduce, under torchrun or srun; rank 0 prints).");
  o.add_options()
    ("what", "train-step, infer, loader, allreduce, seu or rtlsim", cxxopts::value<std::string>())
    ("bits", "bit-width config", cxxopts::value<std::string>()->default_value("float"))
    ("engine", "infer: torch (what eval runs: Float32 or the exact quantized evaluation), int (the export's integer graph), fake-quant (training's forward, quantized --bits)", cxxopts::value<std::string>()->default_value("torch"))
    ("int-path", "infer --engine int: fast (libtorch convolutions over codes) or reference (plain loops)",
     cxxopts::value<std::string>()->default_value("fast"))
    ("batch", "batch size", cxxopts::value<int>()->default_value("8"))
    ("image-size", "HxW", cxxopts::value<std::string>()->default_value("240x240"))
    ("ori-bins", "orientation bins per axis", cxxopts::value<int>()->default_value("16"))
    ("width-mult", "width multiplier", cxxopts::value<double>()->default_value("1.0"))
    ("warmup", "untimed steps", cxxopts::value<int>()->default_value("2"))
    ("steps", "timed steps", cxxopts::value<int>()->default_value("10"))
    ("data", "dataset for the loader benchmark", cxxopts::value<std::string>()->default_value(""))
    ("trials", "seu: upset trials per step (on --batch frames)", cxxopts::value<int>()->default_value("100"));
  add_thread_options(o);
  o.parse_positional({"what"});
  cxxopts::ParseResult r;
  if (!parse_or_help(o, argc, argv, r)) return 0;
  require(r, "what");
  BenchConfig c;
  c.what = r["what"].as<std::string>();
  c.bits = r["bits"].as<std::string>();
  c.engine = r["engine"].as<std::string>();
  c.int_path = r["int-path"].as<std::string>();
  c.batch = r["batch"].as<int>();
  const ImageSize s = parse_image_size(r["image-size"].as<std::string>());
  c.image_h = s.h;
  c.image_w = s.w;
  c.ori_bins = r["ori-bins"].as<int>();
  c.width_mult = r["width-mult"].as<double>();
  c.threads = read_threads(r);
  c.warmup = r["warmup"].as<int>();
  c.steps = r["steps"].as<int>();
  c.data = r["data"].as<std::string>();
  c.workers = read_workers(r);
  c.trials = r["trials"].as<int>();
  const auto result = run_bench(c);
  if (Distributed::instance().rank() == 0) std::printf("%s\n", result.dump().c_str());
  return 0;
}

}  // namespace sq::cli
