// spacequant info: the layer table of Mobile-URSONet's backbone (docs/model.md), or
// with --checkpoint what a checkpoint holds (loaded, its weight checksum checked).
#include <cxxopts.hpp>
#include <iostream>
#include <nlohmann/json.hpp>

#include "cli_common.h"
#include "commands.h"
#include "data/preprocess.h"
#include "models/layer_table.h"
#include "quant/bitwidth_config.h"
#include "train/checkpoint.h"
#include "util/allocator.h"
#include "util/cpus.h"
#include "util/error.h"
#include "util/openmp_wait.h"

namespace sq::cli {

int info(int argc, char** argv) {
  cxxopts::Options opts("spacequant info", "Print the 52 convolutions of the backbone: name, role, "
                                           "shapes, output size, parameters, MACs and bits.");
  opts.add_options()
      ("bits", "bit-width config: float, int8, w<b>a<b>, paper, or a JSON file",
       cxxopts::value<std::string>()->default_value("float"))
      ("image-size", "input size HxW", cxxopts::value<std::string>()->default_value("240x240"))
      ("width-mult", "MobileNetV2 width multiplier", cxxopts::value<double>()->default_value("1.0"))
      ("ori-bins", "orientation bins per axis (N^3 head outputs)",
       cxxopts::value<int>()->default_value("16"))
      ("checkpoint", "instead: load CKPT (its weight checksum is checked) and print what it holds, as JSON",
       cxxopts::value<std::string>()->default_value(""))
      ("json", "print JSON instead of a table")
      ("h,help", "show this help");
  add_thread_options(opts);
  const auto args = opts.parse(argc, argv);
  if (args.count("help")) {
    std::cout << opts.help() << "\n";
    return 0;
  }
  if (const std::string ckpt = args["checkpoint"].as<std::string>(); !ckpt.empty()) {
    LoadedCheckpoint c = load_checkpoint(ckpt);  // errors when the bytes changed after writing
    nlohmann::json j = {{"checkpoint", ckpt},
                        {"format", c.meta.format},
                        {"epoch", c.meta.epoch},
                        {"model", model_config_to_json(c.meta.model)},
                        {"quantized", c.model->quantized()},
                        {"weights_fnv1a", c.meta.weights_checksum},
                        {"world_size", c.meta.train_state.is_object() ? c.meta.train_state.value("world_size", 1) : 1},
                        {"converted_on_load", c.converted}};
    std::cout << j.dump(2) << "\n";
    return 0;
  }

  ModelConfig config;
  const ImageSize size = parse_image_size(args["image-size"].as<std::string>());
  config.image_h = size.h;
  config.image_w = size.w;
  config.width_mult = args["width-mult"].as<double>();
  config.ori_bins = args["ori-bins"].as<int>();
  validate_model_config(config, "spacequant info");

  const std::string bits = args["bits"].as<std::string>();
  const LayerTable table = LayerTable::build(config);
  const LayerTable::BitsFn layer_bits = BitWidthConfig::load(bits, table).bits_fn();
  // What a command started the same way would run with (a data-parallel rank divides
  // the CPUs among its node's ranks; info runs alone).
  const ThreadChoice threads = choose_threads(read_threads(args));
  const int workers = choose_workers(read_workers(args));
  const OpenMpWait wait = openmp_wait();
  if (args.count("json")) {
    nlohmann::json j = table.to_json(layer_bits);
    j["threads"] = threads.threads;
    j["threads_from"] = threads.from;
    j["threads_detail"] = threads.detail;
    j["workers"] = workers;
    j["affinity_cpus"] = affinity_cpus();
    j["online_cpus"] = online_cpus();
    j["openmp"] = {{"OMP_WAIT_POLICY", wait.wait_policy}, {"GOMP_SPINCOUNT", wait.spin_count}, {"set_by", wait.set_by}};
    j["allocator"] = active_allocator();
    std::cout << j.dump(2) << "\n";
  } else {
    std::cout << "Mobile-URSONet backbone, width " << config.width_mult << ", input "
              << config.image_h << "x" << config.image_w << ", bits " << bits << "\n"
              << "allocator: " << active_allocator() << "\n"
              << "threads: " << describe(threads) << ", loader workers " << workers << "\n"
              << "OpenMP waiting: " << (wait.wait_policy.empty() ? "" : "OMP_WAIT_POLICY=" + wait.wait_policy + " ")
              << (wait.spin_count.empty() ? "" : "GOMP_SPINCOUNT=" + wait.spin_count + " ") << "(" << wait.set_by
              << ")\n"
              << table.to_text(layer_bits);
  }
  return 0;
}

}  // namespace sq::cli
