// spacequant import: a PyTorch state dict (torchvision MobileNetV2 backbone or a whole
// Mobile-URSONet) to a spacequant checkpoint, or a QONNX graph (Brevitas' export_qonnx,
// spacequant's own export) to a quantized one (import/qonnx_import.h).
#include <chrono>
#include <cxxopts.hpp>
#include <iostream>

#include "commands.h"
#include "data/preprocess.h"
#include "import/qonnx_import.h"
#include "models/state_dict.h"
#include "models/ursonet.h"
#include "models/weight_import.h"
#include "train/checkpoint.h"
#include "util/error.h"
#include "util/fs.h"
#include "util/cpus.h"

namespace sq::cli {

int import_weights(int argc, char** argv) {
  cxxopts::Options opts("spacequant import",
                        "Convert a torch.save state dict into a spacequant checkpoint: torchvision "
                        "mobilenet_v2 (features.*; classifier.* ignored; heads stay at their "
                        "initialization) or a whole Mobile-URSONet (features.*, pos.*, ori.*); or a QONNX "
                        "graph of a quantized Mobile-URSONet (Brevitas' export_qonnx, spacequant's own export) "
                        "into a quantized checkpoint (docs/import.md).");
  opts.add_options()
      ("torch", "input FILE.pt written by torch.save", cxxopts::value<std::string>())
      ("qonnx", "input MODEL.onnx: a QONNX graph of a quantized Mobile-URSONet (docs/import.md)",
       cxxopts::value<std::string>())
      ("heads", "--qonnx without heads in the graph: take the position / orientation heads of this checkpoint",
       cxxopts::value<std::string>())
      ("backbone-only", "--qonnx without heads anywhere: keep them at their initialization (integer backends only)")
      ("out", "output checkpoint", cxxopts::value<std::string>())
      ("ori-bins", "orientation bins per axis (default: from ori.1.weight, else 16)",
       cxxopts::value<int>())
      ("width-mult", "MobileNetV2 width multiplier", cxxopts::value<double>()->default_value("1.0"))
      ("image-size", "input size HxW recorded in the checkpoint",
       cxxopts::value<std::string>()->default_value("240x240"))
      ("partial", "allow missing and unexpected keys (reported); shapes must still match")
      ("force", "overwrite --out")
      ("threads", "intra-op threads (0 = from the process's CPUs)", cxxopts::value<int>()->default_value("0"))
      ("h,help", "show this help");
  const auto args = opts.parse(argc, argv);
  if (args.count("help")) {
    std::cout << opts.help() << "\n";
    return 0;
  }
  SQ_CHECK(args.count("torch") + args.count("qonnx") == 1, "one of --torch FILE.pt or --qonnx MODEL.onnx is required");
  SQ_CHECK(args.count("out"), "--out CKPT is required");
  set_threads(args["threads"].as<int>());
  const std::string out = args["out"].as<std::string>();
  SQ_CHECK(args.count("force") || !file_exists(out),
           "output '" << out << "' already exists; pass --force to overwrite");
  if (args.count("qonnx")) {
    for (const char* flag : {"ori-bins", "width-mult", "image-size", "partial"})
      SQ_CHECK(!args.count(flag), "--" << flag << " is for --torch; a QONNX graph gives its own");
    QonnxImportOptions o;
    if (args.count("heads")) o.heads = args["heads"].as<std::string>();
    o.allow_missing_heads = args.count("backbone-only") > 0;
    const auto t0 = std::chrono::steady_clock::now();
    const std::string in = args["qonnx"].as<std::string>();
    QonnxImport imported = import_qonnx(in, o);
    save_checkpoint(out, imported.model, imported.meta);
    const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    for (const auto& note : imported.notes) std::cout << "note: " << note << "\n";
    const ModelConfig& c = imported.meta.model;
    std::cout << "wrote '" << out << "' from '" << in << "' (width " << c.width_mult << ", " << c.ori_bins
              << " ori bins, " << c.image_h << "x" << c.image_w << ", quantized) in " << seconds << " s\n";
    return 0;
  }
  SQ_CHECK(!args.count("heads") && !args.count("backbone-only"), "--heads and --backbone-only are for --qonnx");
  const std::string in = args["torch"].as<std::string>();

  const StateDict sd = read_torch_state_dict(in);

  ModelConfig config;
  const ImageSize size = parse_image_size(args["image-size"].as<std::string>());
  config.image_h = size.h;
  config.image_w = size.w;
  config.width_mult = args["width-mult"].as<double>();
  const int file_bins = ori_bins_in_state_dict(sd, in);
  if (args.count("ori-bins")) {
    config.ori_bins = args["ori-bins"].as<int>();
    SQ_CHECK(file_bins == 0 || file_bins == config.ori_bins,
             "--ori-bins " << config.ori_bins << " disagrees with '" << in << "': 'ori.1.weight' has "
                           << file_bins << "^3 rows (" << file_bins << " bins)");
  } else if (file_bins != 0) {
    config.ori_bins = file_bins;
  }
  validate_model_config(config, "spacequant import");

  MobileURSONet model(config);
  const ImportReport r = import_state_dict(model, sd, args.count("partial") > 0, in);

  std::cout << "read " << sd.size() << " tensors from '" << in << "', loaded " << r.load.loaded.size()
            << "\n";
  if (!r.ignored.empty())
    std::cout << "note: ignored " << r.ignored.size()
              << " classifier.* tensors (torchvision's ImageNet classifier)\n";
  if (!r.heads_from_file)
    std::cout << "note: backbone only; heads pos/ori (" << config.ori_bins
              << " bins) keep their initialization\n";
  for (const auto& k : r.load.missing) std::cout << "missing (kept at initialization): " << k << "\n";
  for (const auto& k : r.load.unexpected) std::cout << "unexpected (skipped): " << k << "\n";

  CheckpointMeta meta;
  meta.model = config;
  meta.bits = nullptr;
  meta.epoch = 0;
  save_checkpoint(out, model, meta);
  std::cout << "wrote '" << out << "' (width " << config.width_mult << ", " << config.ori_bins
            << " ori bins, " << config.image_h << "x" << config.image_w << ", Float32)\n";
  return 0;
}

}  // namespace sq::cli
