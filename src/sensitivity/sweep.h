// The layer sensitivity sweep (the paper's Figure 3): for each selected layer, the base
// config with that layer probed (weights binarized by default) and measured by a method:
//   qat      QAT fine-tuned from --init and evaluated on the validation split (the paper's);
//   ptq      the int8 model probed, batch norm re-estimated, evaluated (sensitivity/methods.h);
//   ptq-raw  the same without the re-estimation;
//   hessian  HAWQ-V2's trace x quantization error (sensitivity/methods.h);
//   hessian-int8  the same on the int8 QAT model with the error batch norm cannot absorb.
// Plus baseline runs of the base config: `baseline_repeats` of them, each with its own
// seed (qat: training order and augmentation, on the same split; ptq: the re-estimation
// subset), whose spread is the method's noise. `repeat` R > 0 measures the layers again
// with seed + R (hessian: other batches and Rademacher vectors): a test-retest of the
// method (sensitivity/ranking.h). Every finished run is one line of
// DIR/results.jsonl, skipped on restart; shards split the layers between processes (a
// SLURM job array) that share DIR; methods share DIR too (rows carry the method).
#pragma once

#include <string>
#include <vector>

#include "sensitivity/methods.h"
#include "sensitivity/results.h"
#include "train/trainer.h"

namespace sq {

struct SweepConfig {
  std::string out;           // DIR
  std::string init;          // Float32 (or quantized) checkpoint every run starts from
  SweepMethod method = SweepMethod::Qat;
  int baseline_repeats = 2;  // baselines with seeds seed, seed + 1, ... (the spread); hessian: 1
  int ptq_images = 256;      // ptq: batch-norm re-estimation images
  int hessian_samples = 32;  // hessian: Hutchinson samples
  std::vector<Probe> probes{Probe{}};  // weight:1 by default; several: every layer at each
  int repeat = 0;            // the layer runs' seed offset (0; 1, 2, ... for a test-retest)
  std::string base = "int8"; // base bit-width preset or JSON
  std::vector<int> layers;   // empty = all
  int shard_index = 0, shard_count = 1;
  bool keep_checkpoints = false;  // else each run's .pt files are deleted once recorded
  // The fine-tuning of every run: data, epochs, batch, lr, milestones, seed, threads...
  // (model config and bits are set per run; out is DIR/runs/<run>).
  TrainConfig train;
};

// "0-51", "0,3,7-9", or "roles" (representative_layers); errors name the value and the
// allowed range.
std::vector<int> parse_layer_list(const std::string& text, int num_layers);
// "weight:1", "weight:1,weight:2,act:4" or "weight:1,2,4" (a bare number repeats the kind
// before it); errors name the value.
std::vector<Probe> parse_probe_list(const std::string& text);
// A quick selection that covers every role: the first and last convs, block 1's
// depthwise and projection (the paper's most sensitive after the first), and an expand,
// a depthwise and a projection early, midway and late (blocks 3, 9, 16 at 17 blocks).
std::vector<int> representative_layers(const LayerTable& table);
// Every n-th layer from i ("--shard i/n"); parse_shard reads "i/n".
std::vector<int> shard_layers(const std::vector<int>& layers, int index, int count);
void parse_shard(const std::string& text, int* index, int* count);

struct SweepSummary {
  int ran = 0, skipped = 0;
  int diverged = 0;  // of `ran`: recorded in DIR/diverged.jsonl, not in the rows
  std::vector<SweepRow> rows;  // all rows of DIR after the sweep
};

// Runs the shard's missing runs (the baseline belongs to shard 0).
SweepSummary run_sweep(const SweepConfig& c);

}  // namespace sq
