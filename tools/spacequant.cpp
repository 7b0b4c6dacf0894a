// spacequant <command> [options]: dispatches to tools/cmd_<command>.cpp.
#include <cxxopts.hpp>
#include <cstdio>
#include <cstring>
#include <exception>
#include <string>

#include <torch/version.h>

#include "commands.h"
#include "util/allocator.h"
#include "util/error.h"
#include "util/openmp_wait.h"

namespace {

struct Command {
  const char* name;
  int (*run)(int, char**);
  const char* help;
};

const Command kCommands[] = {
    {"render", sq::cli::render, "render a synthetic SPEED-layout dataset (alias: synth)"},
    {"info", sq::cli::info, "print the layer table"},
    {"import", sq::cli::import_weights, "convert a PyTorch state dict into a checkpoint"},
    {"train", sq::cli::train, "train Mobile-URSONet (Float32, or QAT with --bits)"},
    {"eval", sq::cli::eval, "evaluate a checkpoint (ESA metrics)"},
    {"predict", sq::cli::predict, "write a Kelvins submission CSV"},
    {"inspect", sq::cli::inspect, "quantizer health: scales, clipping, zeros, distinct codes; flags dead quantizers"},
    {"agreement", sq::cli::agreement, "codes per layer: exact evaluation vs integer graph vs fake-quant forward"},
    {"score", sq::cli::score, "score a submission CSV against labels"},
    {"sensitivity", sq::cli::sensitivity, "layer sensitivity sweep: run, merge, plot"},
    {"allocate", sq::cli::allocate, "bit-width config from a sensitivity sweep"},
    {"compare-maps", sq::cli::compare_maps, "train bit-width maps with paired seeds and compare them with confidence intervals"},
    {"codesign", sq::cli::codesign, "the fastest design on a board at the reference map's accuracy: the frame-rate / ESA frontier"},
    {"pareto", sq::cli::pareto, "Pareto figures (ESA with CIs against weight memory and LUT) of compare-maps directories"},
    {"export", sq::cli::export_model, "export a quantized checkpoint: QONNX, integer graph, HLS C++"},
    {"csim", sq::cli::csim, "C-simulate the exported HLS C++ against the integer engine, bit for bit"},
    {"rtlsim", sq::cli::rtlsim, "Simulate the exported Verilog cycle by cycle (Verilator) against the integer engine; FIFO sizing"},
    {"synth-rtl", sq::cli::synth_rtl, "Synthesize the exported Verilog with Yosys (UltraScale+), per unit beside the cost model"},
    {"seu", sq::cli::seu, "single-event-upset campaigns on an export: per-layer vulnerability, ECC and TMR"},
    {"study", sq::cli::study, "the paper's pipeline end to end on a dataset, with report.md (--resume)"},
    {"bench", sq::cli::bench, "benchmarks: train-step, infer, loader (JSON)"},
};

void usage() {
  std::fprintf(stderr, "usage: spacequant <command> [options]   (spacequant <command> --help; spacequant --version)\n\ncommands:\n");
  for (const auto& c : kCommands) std::fprintf(stderr, "  %-12s %s\n", c.name, c.help);
}

}  // namespace

// Before any library initializer (libgomp's reads the environment): util/openmp_wait.h.
static void openmp_defaults(int, char** argv, char** envp) { sq::apply_openmp_wait_defaults(argv, envp); }
__attribute__((section(".preinit_array"), used)) static void (*const kPreinit)(int, char**, char**) = openmp_defaults;

int main(int argc, char** argv) {
  if (argc < 2 || !std::strcmp(argv[1], "--help") || !std::strcmp(argv[1], "-h")) {
    usage();
    return argc < 2 ? 2 : 0;
  }
  if (!std::strcmp(argv[1], "--version")) {
    std::printf("spacequant: libtorch %s, allocator %s\n", TORCH_VERSION, sq::active_allocator().c_str());
    return 0;
  }
  // The dataset renderer's old name ("synth" now means logic synthesis only).
  if (!std::strcmp(argv[1], "synth")) argv[1] = const_cast<char*>("render");
  for (const auto& c : kCommands) {
    if (std::strcmp(argv[1], c.name) != 0) continue;
    try {
      return c.run(argc - 1, argv + 1);
    } catch (const cxxopts::exceptions::exception& e) {
      std::fprintf(stderr, "spacequant %s: %s (see spacequant %s --help)\n", c.name, e.what(), c.name);
      return 2;
    } catch (const std::exception& e) {
      std::fprintf(stderr, "spacequant %s: error: %s\n", c.name, e.what());
      return 1;
    }
  }
  std::fprintf(stderr, "spacequant: unknown command '%s'\n", argv[1]);
  usage();
  return 2;
}
