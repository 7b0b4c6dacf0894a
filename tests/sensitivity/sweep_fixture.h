// Shared by the sweep tests: a tiny Float32 checkpoint (once per process) and the CLI
// arguments of a tiny sweep over it.
#pragma once

#include <unistd.h>

#include <filesystem>
#include <string>

#include "support/test_support.h"
#include "support/tiny_dataset.h"

namespace sq::test {

inline std::string fresh_dir(const std::string& name) {
  const std::string d =
      (std::filesystem::temp_directory_path() / (name + "_" + std::to_string(::getpid()))).string();
  std::filesystem::remove_all(d);
  return d;
}

inline const std::string& tiny_float_checkpoint() {
  static const std::string path = [] {
    const std::string d = fresh_dir("sq_sweep_float");
    auto c = tiny_config(d);
    c.epochs = 3;
    c.augment = false;
    train(c);
    return d + "/best.pt";
  }();
  return path;
}

// `spacequant sensitivity run` over the tiny set: 1 epoch per run, one thread.
inline std::string tiny_sweep_args(const std::string& out, const std::string& layers) {
  return "sensitivity run --data " + tiny_dataset() + " --init " + tiny_float_checkpoint() + " --out " + out +
         " --layers " + layers + " --epochs 1 --milestones 0.9 --calib-steps 1 --no-augment --threads 1 --workers 1"
         " --baseline-repeats 1";
}

}  // namespace sq::test
