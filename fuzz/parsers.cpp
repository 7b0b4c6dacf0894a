#include "parsers.h"

#include <caffe2/serialize/inline_container.h>
#include <torch/torch.h>

#include <filesystem>
#include <fstream>
#include <functional>
#include <map>
#include <nlohmann/json.hpp>

#include "data/camera.h"
#include "data/dataset.h"
#include "export/ir/from_model.h"
#include "export/formats/int_format.h"
#include "io/npy.h"
#include "export/ir/passes.h"
#include "fuzz_input.h"
#include "models/layer_table.h"
#include "models/state_dict.h"
#include "io/torch_save.h"
#include "models/ursonet.h"
#include "quant/bitwidth_config.h"
#include "quant/quant_modules.h"
#include "quant/quantized_ursonet.h"
#include "sensitivity/results.h"
#include "study/study.h"
#include "train/checkpoint.h"
#include "train/metrics.h"
#include "util/error.h"
#include "util/fs.h"

namespace sq::fuzz {

namespace {

using Parser = std::function<void(const uint8_t*, size_t)>;

// torch_pickle: the input is data.pkl inside a valid torch.save zip with two storage
// records ("0": 64 bytes, "1": 8 bytes), so mutations reach the pickle interpreter
// instead of failing the zip's CRCs.
void parse_pickle(const uint8_t* data, size_t size) {
  const std::string path = scratch_dir() + "/archive.pt";
  {
    std::ofstream out(path, std::ios::binary | std::ios::trunc);
    caffe2::serialize::PyTorchStreamWriter writer([&](const void* buf, size_t n) {
      out.write(static_cast<const char*>(buf), static_cast<std::streamsize>(n));
      return n;
    });
    writer.writeRecord("data.pkl", data, size);
    const std::string storage0(64, '\x01'), storage1(8, '\x02');
    writer.writeRecord("data/0", storage0.data(), storage0.size());
    writer.writeRecord("data/1", storage1.data(), storage1.size());
    writer.writeRecord("byteorder", "little", 6);
    writer.writeEndOfFile();
  }
  // Both readings: as a state dict (import) and with libtorch's archive modules taken as
  // dicts (checkpoints).
  try {
    read_torch_state_dict(path);
  } catch (const Error&) {
  }
  TorchReadOptions o;
  o.libtorch_modules = true;
  read_torch_dict(path, o);
}

// int_graph: the input replaces graph.json beside a real export's arrays. An input that
// is a JSON object gets its "fnv1a" checksum restamped, so mutations reach every key
// behind the integrity check (which itself is fuzzed by inputs that are not JSON).
void parse_graph(const uint8_t* data, size_t size) {
  const std::string dir = scratch_dir() + "/int";
  const std::string text(reinterpret_cast<const char*>(data), size);
  const nlohmann::json j = nlohmann::json::parse(text, nullptr, false);
  if (j.is_object()) {
    nlohmann::json stamped = j;
    stamped["fnv1a"] = int_graph_checksum(j);
    write_input("int/graph.json", reinterpret_cast<const uint8_t*>(stamped.dump().data()), stamped.dump().size());
  } else {
    write_input("int/graph.json", data, size);
  }
  read_int_graph(dir);
}

void export_tiny_graph(const std::string& seed_path) {
  ModelConfig c;
  c.width_mult = 0.25;
  c.ori_bins = 4;
  c.image_h = c.image_w = 32;
  torch::manual_seed(3);
  MobileURSONet m = make_ursonet(c, BitWidthConfig::preset("paper", LayerTable::build(c)));
  m->train();
  start_calibration(*m);
  {
    torch::NoGradGuard g;
    m->forward(torch::rand({4, 3, c.image_h, c.image_w}));
  }
  finish_calibration(*m);
  m->eval();
  const std::string dir = scratch_dir() + "/int";
  std::filesystem::create_directories(dir);
  write_int_graph(streamline(build_export_graph(*m)), dir);
  if (!seed_path.empty())
    std::filesystem::copy_file(dir + "/graph.json", seed_path, std::filesystem::copy_options::overwrite_existing);
}

void write_tiny_checkpoint(const std::string& path) {
  CheckpointMeta meta;
  meta.model.width_mult = 0.1;
  meta.model.ori_bins = 2;
  meta.model.image_h = meta.model.image_w = 32;
  const auto bits = BitWidthConfig::preset("w4a4", LayerTable::build(meta.model));
  meta.bits = bits.to_json();
  MobileURSONet m = make_ursonet(meta.model, bits);
  save_checkpoint(path, m, meta);
}

// A parser that reads a file: the input becomes that file.
Parser file_parser(const std::string& name, std::function<void(const std::string&)> parse) {
  return [name, parse](const uint8_t* data, size_t size) { parse(write_input(name, data, size)); };
}

const std::map<std::string, Parser>& parsers() {
  static const std::map<std::string, Parser> p = {
      {"label_json", file_parser("train.json", [](const std::string& f) { read_label_file(f, scratch_dir() + "/images"); })},
      {"camera_json", file_parser("camera.json", [](const std::string& f) { load_camera_json(f); })},
      {"bitwidth_config", file_parser("bits.json",
                                      [](const std::string& f) {
                                        static const LayerTable table = LayerTable::build(ModelConfig{});
                                        BitWidthConfig::load(f, table);
                                      })},
      {"results_jsonl", file_parser("results.jsonl", [](const std::string& f) { read_sweep_results(f); })},
      {"study_json", file_parser("study.json", [](const std::string& f) { study_config_from_json(read_study_state(f)["config"], f); })},
      {"kelvins_csv", file_parser("submission.csv", [](const std::string& f) { read_submission_csv(f); })},
      {"npy", file_parser("array.npy",
                          [](const std::string& f) {
                            const NpyArray a = read_npy(f);
                            npy_as_double(a);
                            if (a.descr != "<f4" && a.descr != "<f8") npy_as_int64(a);
                          })},
      {"checkpoint", file_parser("model.pt", [](const std::string& f) { load_checkpoint(f); })},
      {"torch_zip", file_parser("weights.pt", [](const std::string& f) { read_torch_state_dict(f); })},
      {"torch_pickle", parse_pickle},
      {"int_graph", parse_graph},
  };
  return p;
}

}  // namespace

const std::vector<std::string>& targets() {
  static const std::vector<std::string> t = [] {
    std::vector<std::string> names;
    for (const auto& kv : parsers()) names.push_back(kv.first);
    return names;
  }();
  return t;
}

void init_target(const std::string& target, const std::string& seed_path) {
  SQ_CHECK(parsers().count(target), "fuzz: unknown target '" << target << "'");
  if (target == "int_graph") export_tiny_graph(seed_path);
  if (target == "checkpoint" && !seed_path.empty()) write_tiny_checkpoint(seed_path);
}

bool parse_input(const std::string& target, const uint8_t* data, size_t size) {
  const auto it = parsers().find(target);
  SQ_CHECK(it != parsers().end(), "fuzz: unknown target '" << target << "'");
  try {
    it->second(data, size);
    return true;
  } catch (const sq::Error&) {
    return false;
  }
}

}  // namespace sq::fuzz
