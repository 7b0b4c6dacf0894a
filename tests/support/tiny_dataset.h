// A tiny synthetic SPEED dataset and a tiny training config, rendered once per test
// process (ctest runs tests in parallel processes, so the folder is per process).
#pragma once

#include <unistd.h>

#include <filesystem>
#include <string>

#include "data/render.h"
#include "train/trainer.h"

namespace sq::test {

inline std::string tiny_dataset() {
  static const std::string dir = [] {
    namespace fs = std::filesystem;
    const std::string d = (fs::temp_directory_path() / ("sq_tiny_data_" + std::to_string(::getpid()))).string();
    fs::remove_all(d);
    RenderOptions o;
    o.out_dir = d;
    o.count = 40;
    o.test_count = 4;
    o.width = 160;
    o.height = 100;
    o.seed = 5;
    o.min_distance = 4;
    o.max_distance = 10;
    o.orientation_spread_deg = 60;
    o.progress = false;
    render_dataset(o);
    return d;
  }();
  return dir;
}

// The real architecture at width 0.25, 48x64 input, 4 orientation bins.
inline ModelConfig tiny_model_config() {
  ModelConfig m;
  m.width_mult = 0.25;
  m.ori_bins = 4;
  m.image_h = 48;
  m.image_w = 64;
  return m;
}

// tiny_model_config(), one thread.
inline TrainConfig tiny_config(const std::string& out) {
  TrainConfig c;
  c.data = tiny_dataset();
  c.out = out;
  c.model = tiny_model_config();
  c.batch = 8;
  c.threads = 1;  // bit-identical reruns
  c.force = true;
  return c;
}

}  // namespace sq::test
