// The layer sensitivity sweep (SPEC section 7, the paper's Figure 3): for each selected
// layer, the base config with that layer probed (weights binarized by default), QAT
// fine-tuned from a Float32 checkpoint and evaluated on the validation split; plus one
// baseline run of the base config. Every finished run is one line of
// DIR/results.jsonl and is skipped on restart; shards split the layers between
// processes (a SLURM job array) that share DIR.
#pragma once

#include <string>
#include <vector>

#include "sensitivity/results.h"
#include "train/trainer.h"

namespace sq {

struct SweepConfig {
  std::string out;           // DIR
  std::string init;          // Float32 (or quantized) checkpoint every run starts from
  Probe probe;               // weight:1 by default
  std::string base = "int8"; // base bit-width preset or JSON
  std::vector<int> layers;   // empty = all
  int shard_index = 0, shard_count = 1;
  bool keep_checkpoints = false;  // else each run's .pt files are deleted once recorded
  // The fine-tuning of every run: data, epochs, batch, lr, milestones, seed, threads...
  // (model config and bits are set per run; out is DIR/runs/<run>).
  TrainConfig train;
};

// "0-51", "0,3,7-9"; errors name the value and the allowed range.
std::vector<int> parse_layer_list(const std::string& text, int num_layers);
// Every n-th layer from i ("--shard i/n"); parse_shard reads "i/n".
std::vector<int> shard_layers(const std::vector<int>& layers, int index, int count);
void parse_shard(const std::string& text, int* index, int* count);

struct SweepSummary {
  int ran = 0, skipped = 0;
  std::vector<SweepRow> rows;  // all rows of DIR after the sweep
};

// Runs the shard's missing runs (the baseline belongs to shard 0).
SweepSummary run_sweep(const SweepConfig& c);

}  // namespace sq
