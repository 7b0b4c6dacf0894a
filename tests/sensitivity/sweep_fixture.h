// Shared by the sweep tests: a tiny Float32 checkpoint (once per process) and the CLI
// arguments of a tiny sweep over it.
#pragma once

#include <signal.h>
#include <unistd.h>

#include <filesystem>
#include <string>
#include <vector>

#include "sensitivity/sweep.h"
#include "support/test_support.h"
#include "support/tiny_dataset.h"
#include "util/fs.h"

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

// A sweep over the tiny checkpoint into a fresh DIR named `name`: the tiny training
// config, one calibration batch.
inline SweepConfig tiny_sweep_config(const std::string& name, const std::vector<int>& layers) {
  SweepConfig c;
  c.out = fresh_dir(name);
  c.init = tiny_float_checkpoint();
  c.layers = layers;
  c.train = tiny_config("");
  c.train.calib_steps = 1;
  return c;
}

// `spacequant sensitivity run` over the tiny set: 1 epoch per run, one thread.
inline std::string tiny_sweep_args(const std::string& out, const std::string& layers) {
  return "sensitivity run --data " + tiny_dataset() + " --init " + tiny_float_checkpoint() + " --out " + out +
         " --layers " + layers + " --epochs 1 --milestones 0.9 --calib-steps 1 --no-augment --threads 1 --workers 1"
         " --baseline-repeats 1";
}

// The CLI with `args` in the background, its output to `log`; returns its pid.
inline int start_cli_in_background(const std::string& args, const std::string& log) {
  const std::string pid_file = log + ".pid";
  const auto r = run_shell("(" + std::string(SPACEQUANT_CLI_PATH) + " " + args + " > " + log + " 2>&1 & echo $! > " +
                           pid_file + ")");
  if (r.rc != 0) return -1;
  return std::stoi(read_text_file(pid_file));
}

// kill -9, and back when the process is gone.
inline void kill_and_wait(int pid) {
  ::kill(pid, SIGKILL);
  run_shell("while kill -0 " + std::to_string(pid) + " 2>/dev/null; do sleep 0.05; done");
}

}  // namespace sq::test
