// Benchmarks (bench/README.md): warm-up, then repeated timed steps; one JSON object
// {"what", "bits", "engine", "int_path", "batch", "image_size", "threads", "steps", "median_s", "min_s",
//  "max_s", "images_per_s", "peak_rss_mb", "allocator"}. Speed is measured here, never asserted.
#pragma once

#include <nlohmann/json_fwd.hpp>
#include <string>

namespace sq {

struct BenchConfig {
  std::string what = "train-step";  // train-step | infer | loader | allreduce | seu | rtlsim
  std::string bits = "float";
  // infer: torch (what eval runs: Float32, or the exact quantized evaluation), int (the
  // export's integer graph), fake-quant (training's forward of a quantized model)
  std::string engine = "torch";
  std::string int_path = "fast";  // --engine int: fast or reference
  int batch = 8;
  int image_h = 240, image_w = 240;
  int ori_bins = 16;
  double width_mult = 1.0;
  int threads = 0;   // 0 = from the process's CPUs
  int warmup = 2;
  int steps = 10;
  std::string data;  // loader: dataset to decode (required for "loader")
  int workers = -1;  // loader threads; -1 = from the CPUs
  int trials = 100;  // seu: trials per step (one design-scope campaign on `batch` frames)
};

nlohmann::json run_bench(const BenchConfig& c);

}  // namespace sq
