// The exported files: QONNX passes onnx.checker and, run by an independent NumPy
// interpreter (qonnx_reference.py), reproduces the libtorch fake-quant model; the
// integer graph's files load back into an engine that gives the same codes and NumPy
// reads its arrays; the CLI refuses a Float32 checkpoint and never leaves a half-written
// directory.
#include <gtest/gtest.h>
#include <onnx/onnx_pb.h>
#include <torch/torch.h>

#include <cctype>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <set>
#include <nlohmann/json.hpp>

#include "export/exporter.h"
#include "export/ir/from_model.h"
#include "export/formats/int_format.h"
#include "export/engine/int_graph_runner.h"
#include "io/npy.h"
#include "export/ir/passes.h"
#include "export/formats/qonnx.h"
#include "quant/exact_evaluator.h"
#include "support/quant_models.h"
#include "support/test_support.h"
#include "train/checkpoint.h"
#include "util/fs.h"

namespace fs = std::filesystem;

namespace {

using namespace sq::test;

std::string fresh(const std::string& name) {
  const fs::path d = fs::temp_directory_path() / name;
  fs::remove_all(d);
  fs::create_directories(d);
  return d.string();
}

torch::Tensor load_npy_tensor(const std::string& path) {
  const sq::NpyArray a = sq::read_npy(path);
  auto v = sq::npy_as_double(a);
  return torch::tensor(v, torch::kFloat64).reshape(a.shape);
}

void save_input(const torch::Tensor& x, const std::string& path) {
  const auto c = x.contiguous();
  std::vector<float> v(c.data_ptr<float>(), c.data_ptr<float>() + c.numel());
  std::ofstream(path, std::ios::binary) << sq::npy_serialize(sq::npy_float32(v, c.sizes().vec()));
}

// Runs the NumPy interpreter on `model.onnx`; outputs land in dir/<name>.npy.
void run_reference(const std::string& dir) {
  const auto r = run_shell(std::string(SPACEQUANT_PYTHON) + " " + SPACEQUANT_SOURCE_DIR +
                           "/tests/export/qonnx_reference.py " + dir + "/model.onnx " + dir + "/input.npy " + dir);
  ASSERT_EQ(r.rc, 0) << r.output;
}

void expect_qonnx_reproduces_fake_quant(sq::MobileURSONet& m, const sq::ModelConfig& c, const std::string& name) {
  SCOPED_TRACE(name);
  torch::NoGradGuard no_grad;
  const sq::ExportGraph g = sq::build_export_graph(*m);
  const auto x = pixels(1, c, 9);

  // Backbone only: the output codes, against the fake-quant backbone's.
  const std::string bdir = fresh("sq_qonnx_backbone_" + name);
  sq::write_qonnx(g, bdir + "/model.onnx", true);
  save_input(x, bdir + "/input.npy");
  run_reference(bdir);
  const sq::QuantTensor fake = sq::fake_quant_codes(*m, x);
  const auto codes = load_npy_tensor(bdir + "/" + g.output + ".npy") / fake.scale;
  ASSERT_EQ(codes.sizes(), fake.codes.sizes());
  EXPECT_LT((codes - codes.round()).abs().max().item<double>(), 1e-3);  // on the quantizer's grid
  const auto diff = (codes.round() - fake.codes).abs();
  // Both are float32 computations summed in different orders: a code may differ by one
  // step where a value lies within rounding error of a tie, nowhere else.
  EXPECT_LE(diff.max().item<double>(), 1);
  const int64_t differ = diff.gt(0).sum().item<int64_t>();
  EXPECT_LE(differ, fake.codes.numel() / 500) << "codes differ";
  std::printf("QONNX %s: %lld of %lld backbone codes differ from fake quant\n", name.c_str(),
              static_cast<long long>(differ), static_cast<long long>(fake.codes.numel()));
  EXPECT_GT(fake.codes.abs().sum().item<double>(), 0);

  // With the heads: the model's two outputs.
  const std::string fdir = fresh("sq_qonnx_full_" + name);
  sq::write_qonnx(g, fdir + "/model.onnx", false);
  save_input(x, fdir + "/input.npy");
  run_reference(fdir);
  auto [logits, pos] = m->forward(x);
  const auto ref_logits = load_npy_tensor(fdir + "/ori_logits.npy");
  const auto ref_pos = load_npy_tensor(fdir + "/pos.npy");
  EXPECT_LT((ref_logits - logits.to(torch::kFloat64)).abs().max().item<double>(), 1e-3);
  EXPECT_LT((ref_pos - pos.to(torch::kFloat64)).abs().max().item<double>(), 1e-3);
}

TEST(ExportFiles, QonnxPassesTheCheckerAndReproducesFakeQuantPaper) {
  const auto c = small_config();
  auto m = trained_like("paper", c);
  expect_qonnx_reproduces_fake_quant(m, c, "paper");
}

TEST(ExportFiles, QonnxWithBinarizedWeightsUsesBipolarQuant) {
  const auto c = small_config();
  auto m = trained_like("w1a2", c);
  const std::string bytes = sq::qonnx_model_bytes(sq::build_export_graph(*m), true);
  EXPECT_NE(bytes.find("BipolarQuant"), std::string::npos);
  expect_qonnx_reproduces_fake_quant(m, c, "w1a2");
}

// Every graph input and output has a static batch dimension (qonnx's executor and FINN
// need one): 1 by default, the given one otherwise, never a symbolic name.
TEST(ExportFiles, QonnxHasAStaticBatch) {
  const auto c = small_config();
  auto m = trained_like("paper", c);
  const sq::ExportGraph g = sq::build_export_graph(*m);
  for (const int64_t batch : {int64_t{1}, int64_t{4}}) {
    for (const bool backbone_only : {true, false}) {
      onnx::ModelProto model;
      ASSERT_TRUE(model.ParseFromString(sq::qonnx_model_bytes(g, backbone_only, batch)));
      std::vector<const onnx::ValueInfoProto*> ends;
      for (const auto& v : model.graph().input()) ends.push_back(&v);
      for (const auto& v : model.graph().output()) ends.push_back(&v);
      ASSERT_EQ(ends.size(), backbone_only ? 2u : 3u);
      for (const auto* v : ends) {
        const auto& d = v->type().tensor_type().shape().dim(0);
        EXPECT_FALSE(d.has_dim_param()) << v->name();
        EXPECT_EQ(d.dim_value(), batch) << v->name();
      }
    }
  }
  EXPECT_NE(error_of([&] { sq::qonnx_model_bytes(g, true, 0); }).find("batch 0"), std::string::npos);
}

// FINN's form of the model (export --format finn): no Quant on the graph input, which
// carries the input quantizer's codes annotated UINT8 (FINN's finn_datatype) and a Mul
// by its scale, producing the value the Quant produced; every other node is the float
// model's, unchanged; batch 1.
TEST(ExportFiles, FinnModelTakesUint8CodesWithoutAnInputQuant) {
  const auto c = small_config();
  auto m = trained_like("paper", c);
  const sq::ExportGraph g = sq::build_export_graph(*m);
  onnx::ModelProto as_float, as_codes;
  ASSERT_TRUE(as_float.ParseFromString(sq::qonnx_model_bytes(g, true, 1)));
  ASSERT_TRUE(as_codes.ParseFromString(sq::qonnx_model_bytes(g, true, 1, sq::QonnxInput::Codes)));
  const auto& fg = as_float.graph();
  const auto& cg = as_codes.graph();
  ASSERT_EQ(cg.input_size(), 1);
  const std::string input = cg.input(0).name();
  EXPECT_EQ(cg.input(0).type().tensor_type().shape().dim(0).dim_value(), 1);
  // The float model quantizes its input as QuantReLU: Relu, then the unsigned Quant.
  ASSERT_EQ(fg.node_size(), cg.node_size() + 1);
  EXPECT_EQ(fg.node(0).op_type(), "Relu");
  EXPECT_EQ(fg.node(0).input(0), input);
  EXPECT_EQ(fg.node(1).op_type(), "Quant");
  EXPECT_EQ(fg.node(1).input(0), fg.node(0).output(0));
  for (const auto& n : fg.node()) {  // the input is read by the Relu alone
    if (&n == &fg.node(0)) continue;
    EXPECT_EQ(std::find(n.input().begin(), n.input().end(), input), n.input().end()) << n.name();
  }
  // The codes model: a Mul by the input scale giving the Quant's output, then the same nodes.
  const auto& mul = cg.node(0);
  EXPECT_EQ(mul.op_type(), "Mul");
  EXPECT_EQ(mul.input(0), input);
  EXPECT_EQ(mul.output(0), fg.node(1).output(0));
  const sq::Node& q = *g.consumers(g.input).at(0);
  bool scale_found = false;
  for (const auto& t : cg.initializer()) {
    if (t.name() != mul.input(1)) continue;
    EXPECT_FLOAT_EQ(t.float_data(0), static_cast<float>(q.quant.scale));
    scale_found = true;
  }
  EXPECT_TRUE(scale_found);
  for (int i = 1; i < cg.node_size(); ++i) {
    EXPECT_EQ(cg.node(i).SerializeAsString(), fg.node(i + 1).SerializeAsString()) << cg.node(i).name();
    EXPECT_EQ(std::find(cg.node(i).input().begin(), cg.node(i).input().end(), input), cg.node(i).input().end());
  }
  ASSERT_EQ(cg.quantization_annotation_size(), 1);
  EXPECT_EQ(cg.quantization_annotation(0).tensor_name(), input);
  EXPECT_EQ(cg.quantization_annotation(0).quant_parameter_tensor_names(0).key(), "finn_datatype");
  EXPECT_EQ(cg.quantization_annotation(0).quant_parameter_tensor_names(0).value(), "UINT8");
  EXPECT_EQ(fg.quantization_annotation_size(), 0);
}

TEST(ExportFiles, IntegerGraphFilesLoadBackAndNumpyReadsThem) {
  const auto c = small_config();
  auto m = trained_like("paper", c);
  const sq::ExportGraph g = sq::streamline(sq::build_export_graph(*m));
  const std::string dir = fresh("sq_int_graph");
  sq::write_int_graph(g, dir);
  const sq::IntGraphRunner from_files(sq::read_int_graph(dir));
  const sq::IntGraphRunner from_model(*m);
  const auto x = pixels(2, c, 4);
  const auto a = from_files.codes(x), b = from_model.codes(x);
  EXPECT_EQ(a.scale, b.scale);
  EXPECT_TRUE(torch::equal(a.codes, b.codes));
  EXPECT_TRUE(torch::equal(a.codes, sq::ExactEvaluator(*m).codes(x).codes));
  const sq::Value& out = from_files.engine().graph().value(g.output);
  EXPECT_EQ(out.type.name(), "UINT4");

  // NumPy: every array graph.json names loads, with the datatype's bounds respected.
  const std::string script =
      "import json, numpy as np\n"
      "d = '" + dir + "'\n"
      "g = json.load(open(d + '/graph.json'))\n"
      "n = 0\n"
      "for node in g['nodes']:\n"
      "    if node['op'] == 'Conv':\n"
      "        w = np.load(d + '/' + node['weights'])\n"
      "        assert w.dtype == np.int8 and w.shape[0] == node['out_channels'], node['name']\n"
      "        b = int(node['weight_datatype'][3:]) if node['weight_datatype'] != 'BIPOLAR' else 2\n"
      "        assert np.abs(w).max() <= 2 ** (b - 1) - 1, node['name']\n"
      "        n += 1\n"
      "    if node['op'] == 'MultiThreshold':\n"
      "        t = np.load(d + '/' + node['thresholds'])\n"
      "        assert t.dtype == np.int64 and (np.diff(t, axis=1) >= 0).all(), node['name']\n"
      "        n += 1\n"
      "print(n)\n";
  std::ofstream(dir + "/check.py") << script;
  const auto r = run_shell(std::string(SPACEQUANT_PYTHON) + " " + dir + "/check.py");
  ASSERT_EQ(r.rc, 0) << r.output;
  EXPECT_GE(std::stoi(r.output), 52 * 2);
}

// docs/integer-graph.md documents the format: every key a real export writes (top
// level, values, nodes of every op, heads) and every op is named on that page.
TEST(ExportFiles, EveryKeyOfTheIntegerGraphIsDocumented) {
  const auto c = small_config();
  auto m = trained_like("paper", c);
  const std::string dir = fresh("sq_int_graph_doc");
  sq::write_int_graph(sq::streamline(sq::build_export_graph(*m)), dir);
  const nlohmann::json j = nlohmann::json::parse(std::ifstream(dir + "/graph.json"));
  std::ifstream page(std::string(SPACEQUANT_SOURCE_DIR) + "/docs/integer-graph.md");
  const std::string doc((std::istreambuf_iterator<char>(page)), std::istreambuf_iterator<char>());
  ASSERT_FALSE(doc.empty());
  std::set<std::string> keys;
  for (const auto& item : j.items()) keys.insert(item.key());
  for (const auto& v : j.at("values"))
    for (const auto& item : v.items()) keys.insert(item.key());
  for (const auto& n : j.at("nodes")) {
    keys.insert(n.at("op").get<std::string>());
    for (const auto& item : n.items()) keys.insert(item.key());
  }
  for (const auto& item : j.at("heads").items()) {
    keys.insert(item.key());
    if (item.value().is_object())
      for (const auto& sub : item.value().items()) keys.insert(sub.key());
  }
  EXPECT_GE(keys.size(), 30u);
  for (const std::string& k : keys) EXPECT_NE(doc.find("`" + k + "`"), std::string::npos) << "'" << k << "' is not in docs/integer-graph.md";
}

TEST(ExportFiles, ReadingABrokenGraphNamesTheFileAndKey) {
  const auto c = small_config();
  auto m = trained_like("paper", c);
  const std::string dir = fresh("sq_int_graph_broken");
  sq::write_int_graph(sq::streamline(sq::build_export_graph(*m)), dir);
  auto j = nlohmann::json::parse(std::ifstream(dir + "/graph.json"));
  j["nodes"][1].erase("weights");
  j["fnv1a"] = sq::int_graph_checksum(j);  // a consistent graph with a key missing
  std::ofstream(dir + "/graph.json") << j.dump();
  const std::string e = error_of([&] { sq::read_int_graph(dir); });
  EXPECT_NE(e.find("graph.json"), std::string::npos) << e;
  EXPECT_NE(e.find("'weights'"), std::string::npos) << e;
}

// Bytes changed after export: one digit of graph.json, one byte of an array file, an
// array name leaving the folder. Each is refused by name; the intact export reads.
TEST(ExportFiles, ACorruptedGraphOrArrayIsRefusedNeverRun) {
  const auto c = small_config();
  auto m = trained_like("paper", c);
  const std::string dir = fresh("sq_int_graph_corrupt");
  sq::write_int_graph(sq::streamline(sq::build_export_graph(*m)), dir);
  EXPECT_NO_THROW(sq::read_int_graph(dir));
  const std::string graph = dir + "/graph.json";
  const std::string original = sq::read_text_file(graph);

  // A scale's digit: still valid JSON, a different graph.
  std::string text = original;
  const size_t at = text.find("\"output_scale\": ") + 16;
  ASSERT_TRUE(std::isdigit(static_cast<unsigned char>(text[at + 2]))) << text.substr(at, 20);
  text[at + 2] = text[at + 2] == '9' ? '1' : text[at + 2] + 1;
  std::ofstream(graph, std::ios::trunc) << text;
  std::string e = error_of([&] { sq::read_int_graph(dir); });
  EXPECT_NE(e.find("graph.json"), std::string::npos) << e;
  EXPECT_NE(e.find("checksum"), std::string::npos) << e;
  std::ofstream(graph, std::ios::trunc) << original;

  // One byte of a weight array.
  auto j = nlohmann::json::parse(original);
  const std::string weights = dir + "/" + j["nodes"][1]["weights"].get<std::string>();
  std::string bytes = sq::read_text_file(weights);
  bytes[bytes.size() - 1] ^= 0x01;
  std::ofstream(weights, std::ios::binary | std::ios::trunc) << bytes;
  e = error_of([&] { sq::read_int_graph(dir); });
  EXPECT_NE(e.find(weights), std::string::npos) << e;
  EXPECT_NE(e.find("checksum"), std::string::npos) << e;

  // An array name with a path, even with a matching checksum.
  j["nodes"][1]["weights"] = "../x.npy";
  j["fnv1a"] = sq::int_graph_checksum(j);
  std::ofstream(graph, std::ios::trunc) << j.dump();
  e = error_of([&] { sq::read_int_graph(dir); });
  EXPECT_NE(e.find("'../x.npy'"), std::string::npos) << e;
  EXPECT_NE(e.find("plain file names"), std::string::npos) << e;
}

// Checkpoints for the CLI: a quantized and a Float32 one.
std::string save(sq::MobileURSONet m, const sq::ModelConfig& c, const std::string& name) {
  const std::string path = (fs::temp_directory_path() / name).string();
  sq::CheckpointMeta meta;
  meta.model = c;
  sq::save_checkpoint(path, m, meta);
  return path;
}

TEST(ExportCli, WritesEveryFormatAndReportsDatatypes) {
  const auto c = small_config();
  const std::string ckpt = save(trained_like("paper", c), c, "sq_export_paper.pt");
  const std::string out = (fs::temp_directory_path() / "sq_export_cli").string();
  fs::remove_all(out);
  auto r = run_cli("export --checkpoint " + ckpt + " --out " + out);
  ASSERT_EQ(r.rc, 0) << r.output;
  EXPECT_NE(r.output.find("features.1.conv.0.0"), std::string::npos) << r.output;
  EXPECT_NE(r.output.find("UINT4"), std::string::npos);
  for (const char* f : {"model.onnx", "int/graph.json", "export.json"}) EXPECT_TRUE(fs::exists(out + "/" + f)) << f;
  const auto meta = nlohmann::json::parse(std::ifstream(out + "/export.json"));
  EXPECT_EQ(meta["output"]["datatype"], "UINT4");
  EXPECT_EQ(meta["qonnx_batch"], 1);
  fs::remove_all(out + "5");
  r = run_cli("export --checkpoint " + ckpt + " --out " + out + "5 --batch 0");
  EXPECT_EQ(r.rc, 1);
  EXPECT_NE(r.output.find("--batch 0"), std::string::npos) << r.output;
  EXPECT_FALSE(fs::exists(out + "5"));

  // An existing export is kept unless --force, and --force replaces it whole.
  r = run_cli("export --checkpoint " + ckpt + " --out " + out + " --format int");
  EXPECT_NE(r.rc, 0);
  EXPECT_NE(r.output.find("--force"), std::string::npos) << r.output;
  EXPECT_TRUE(fs::exists(out + "/model.onnx"));
  r = run_cli("export --checkpoint " + ckpt + " --out " + out + " --format int --force");
  ASSERT_EQ(r.rc, 0) << r.output;
  EXPECT_FALSE(fs::exists(out + "/model.onnx"));  // replaced, not merged
  EXPECT_TRUE(fs::exists(out + "/int/graph.json"));
  for (const auto& e : fs::directory_iterator(fs::temp_directory_path()))
    EXPECT_EQ(e.path().filename().string().find("sq_export_cli."), std::string::npos) << e.path();  // no .partial / .old

  r = run_cli("export --checkpoint " + ckpt + " --out " + out + "2 --format int,vhdl");
  EXPECT_NE(r.rc, 0);
  EXPECT_NE(r.output.find("'vhdl'"), std::string::npos) << r.output;

  // hls,finn: the folding for a frame rate by unit and by FINN node, FINN's model, a report.
  fs::remove_all(out + "3");
  r = run_cli("export --checkpoint " + ckpt + " --out " + out + "3 --format hls,finn --target-fps 2000");
  ASSERT_EQ(r.rc, 0) << r.output;
  EXPECT_NE(r.output.find("target met"), std::string::npos) << r.output;
  EXPECT_NE(r.output.find(": fits"), std::string::npos) << r.output;
  const auto folding = nlohmann::json::parse(std::ifstream(out + "3/hls/folding.json"));
  EXPECT_TRUE(folding.contains("Defaults"));
  EXPECT_TRUE(folding["features.18.0"].contains("PE"));
  EXPECT_FALSE(folding["features.18.0"].contains("op_type"));
  EXPECT_EQ(folding["features.3.add"]["inFIFODepths"].size(), 2u);  // shortcut and branch
  const auto finn = nlohmann::json::parse(std::ifstream(out + "3/finn/folding_config.json"));
  EXPECT_TRUE(finn.contains("Defaults") && finn.contains("MVAU_hls_0") && finn.contains("VVAU_hls_0"));
  EXPECT_TRUE(finn.contains("FMPadding_rtl_0") && finn.contains("ConvolutionInputGenerator_rtl_0"));
  EXPECT_TRUE(fs::exists(out + "3/finn/model.onnx"));
  // FINN's streamlined model and the build script that reads it and the folding config.
  EXPECT_TRUE(fs::exists(out + "3/finn/model_streamlined.onnx"));
  const std::string build_py = sq::read_text_file(out + "3/finn/build.py");
  EXPECT_NE(build_py.find("HARDWARE_NODES = " + std::to_string(finn.size() - 1) + " "), std::string::npos);
  for (const char* f : {"model_streamlined.onnx", "folding_config.json"}) {
    EXPECT_NE(build_py.find(std::string("\"") + f + "\""), std::string::npos) << f;
    EXPECT_TRUE(fs::exists(out + "3/finn/" + f)) << f;
  }
  EXPECT_TRUE(fs::exists(out + "3/hls/run_hls.tcl"));
  // export.json carries the folding's numbers: those of the folding done here, its text
  // the totals folding.md shows.
  const auto record = nlohmann::json::parse(std::ifstream(out + "3/export.json"));
  const sq::FoldingPlan by_hand = sq::fold_checkpoint(ckpt, 2000, 187.5, "zcu104");
  EXPECT_DOUBLE_EQ(record["folding"]["total"]["lut"].get<double>(), by_hand.total.lut);
  EXPECT_DOUBLE_EQ(record["folding"]["total"]["bram18"].get<double>(), by_hand.total.bram18);
  EXPECT_EQ(record["folding"]["fits"].get<bool>(), by_hand.fits);
  EXPECT_EQ(record["folding"]["cycles_per_frame"].get<int64_t>(), by_hand.cycles_per_frame);
  EXPECT_EQ(record["folding"]["text"].get<std::string>(), sq::folding_totals_text(by_hand));
  EXPECT_NE(sq::read_text_file(out + "3/hls/folding.md").find(record["folding"]["text"].get<std::string>()), std::string::npos);
  EXPECT_GT(record["fifos"]["count"].get<int64_t>(), 10);
  // --deploy-size: the same weights for another input size; the graph is that size's.
  fs::remove_all(out + "7");
  const auto deployed = run_cli("export --checkpoint " + ckpt + " --out " + out + "7 --format int --deploy-size 64x96");
  ASSERT_EQ(deployed.rc, 0) << deployed.output;
  EXPECT_EQ(nlohmann::json::parse(std::ifstream(out + "7/export.json"))["image_size"], nlohmann::json::array({64, 96}));
  const auto graph = nlohmann::json::parse(std::ifstream(out + "7/int/graph.json"));
  int first_conv = 0;  // the stride-2 first conv's output: half the deployment size
  for (const auto& v : graph["values"])
    if (v["name"] == "features.0.0") {
      EXPECT_EQ(v["shape"][1], 32);
      EXPECT_EQ(v["shape"][2], 48);
      ++first_conv;
    }
  EXPECT_EQ(first_conv, 1);
  const auto misspelt = run_cli("export --checkpoint " + ckpt + " --out " + out + "8 --format int --deploy-size 64by96");
  EXPECT_NE(misspelt.rc, 0);
  EXPECT_NE(misspelt.output.find("64by96"), std::string::npos) << misspelt.output;
  fs::remove_all(out + "6");
  const auto over = run_cli("export --checkpoint " + ckpt + " --out " + out + "6 --format hls --max-utilization 1.5");
  EXPECT_EQ(over.rc, 1);
  EXPECT_NE(over.output.find("--max-utilization 1.5"), std::string::npos) << over.output;
  EXPECT_FALSE(fs::exists(out + "6"));
  EXPECT_NE(r.output.find("FIFOs:"), std::string::npos) << r.output;
  EXPECT_TRUE(fs::exists(out + "3/hls/folding.md"));
  fs::remove_all(out + "4");
  r = run_cli("export --checkpoint " + ckpt + " --out " + out + "4 --format hls --board pynq");
  EXPECT_EQ(r.rc, 1);
  EXPECT_NE(r.output.find("'pynq'"), std::string::npos) << r.output;
  EXPECT_FALSE(fs::exists(out + "4"));
}

TEST(ExportCli, Float32CheckpointIsAClearError) {
  const auto c = small_config();
  const std::string ckpt = save(sq::MobileURSONet(c), c, "sq_export_float.pt");
  const std::string out = (fs::temp_directory_path() / "sq_export_float_out").string();
  fs::remove_all(out);
  const auto r = run_cli("export --checkpoint " + ckpt + " --out " + out + " --format int");
  EXPECT_EQ(r.rc, 1);
  EXPECT_NE(r.output.find("Float32"), std::string::npos) << r.output;
  EXPECT_NE(r.output.find(ckpt), std::string::npos) << r.output;
  EXPECT_FALSE(fs::exists(out));
}

TEST(ExportCli, UnwritableOutputLeavesNothingBehind) {
  const auto c = small_config();
  const std::string ckpt = save(trained_like("paper", c), c, "sq_export_paper2.pt");
  const std::string blocker = fresh("sq_export_blocker") + "/file";
  std::ofstream(blocker) << "not a directory";
  const auto r = run_cli("export --checkpoint " + ckpt + " --out " + blocker + "/out");
  EXPECT_EQ(r.rc, 1);
  EXPECT_NE(r.output.find(blocker + "/out"), std::string::npos) << r.output;
  EXPECT_EQ(std::distance(fs::directory_iterator(fs::path(blocker).parent_path()), fs::directory_iterator()), 1);
}

}  // namespace
