// Small option helpers shared by the sub-commands (parsing only; no work).
#pragma once

#include <cxxopts.hpp>
#include <string>
#include <vector>

#include "util/error.h"

namespace sq {
struct TrainConfig;
struct CompareMapsConfig;
}

namespace sq::cli {

// Parses argv; prints help and returns false when --help was given.
bool parse_or_help(cxxopts::Options& options, int argc, char** argv, cxxopts::ParseResult& out);
// "0.5,0.75" -> {0.5, 0.75}; errors name the flag and the value.
std::vector<double> parse_number_list(const std::string& flag, const std::string& text);
// The same, whole numbers: "3,4,6" -> {3, 4, 6}.
std::vector<int> parse_int_list(const std::string& flag, const std::string& text);
// Requires a flag to be present; error names it.
void require(const cxxopts::ParseResult& r, const std::string& flag);

// --threads N (0 = chosen from the process's CPUs, util/cpus.h) and, with `workers`,
// --workers auto|N (loader threads; 0 = decode in the calling thread).
void add_thread_options(cxxopts::Options& options, bool workers = true);
int read_threads(const cxxopts::ParseResult& r);
int read_workers(const cxxopts::ParseResult& r);  // -1 = auto

// Data parallel under torchrun / srun: --dist-backend, --dist-timeout, --sync-bn.
void add_data_parallel_options(cxxopts::Options& options);
void read_data_parallel_options(const cxxopts::ParseResult& r, TrainConfig& c);

// A diverged run's restarts (train/divergence.h): --retries N (default `retries`) and
// --retry-lr-factor F.
void add_retry_options(cxxopts::Options& options, int retries);
void read_retry_options(const cxxopts::ParseResult& r, TrainConfig& c);

// QAT runs from a Float32 checkpoint (sensitivity run, compare-maps): --data, --init,
// --epochs, --milestones, --lr, --batch, --image-size (default the checkpoint's: 0),
// --calib-steps, --seed, --no-augment, --device, the thread and data-parallel options, and
// the retry options with 2 retries: one diverging run does not end the job.
void add_qat_run_options(cxxopts::Options& options, const std::string& milestones);
void read_qat_run_options(const cxxopts::ParseResult& r, TrainConfig& t);

// Paired comparisons of maps (compare-maps, codesign): --seeds, --selection-split,
// --report-split, --holdout-fraction, --margin, --bootstrap, with the QAT run options.
void add_paired_comparison_options(cxxopts::Options& options);
void read_paired_comparison_options(const cxxopts::ParseResult& r, CompareMapsConfig& c);

// --deploy-size HxW (export, codesign) into h, w; unset or empty: 0, 0 (the training's size).
void read_deploy_size(const cxxopts::ParseResult& r, int& h, int& w);

}  // namespace sq::cli
