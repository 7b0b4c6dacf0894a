// import --qonnx: spacequant's own QONNX export imported back gives the same codes,
// poses and integer graph; a Brevitas-style graph written with python3-onnx (and the same
// graph after cleanup-style rewrites) imports and equals its NumPy evaluation; every
// form the importer does not accept is an error naming the node.
#include <gtest/gtest.h>
#include <onnx/onnx_pb.h>
#include <torch/torch.h>
#include <unistd.h>

#include <filesystem>
#include <fstream>
#include <set>
#include <sstream>

#include "export/formats/int_format.h"
#include "export/formats/qonnx.h"
#include "export/ir/from_model.h"
#include "export/ir/passes.h"
#include "import/qonnx_import.h"
#include "io/npy.h"
#include "quant/exact_evaluator.h"
#include "support/quant_models.h"
#include "support/test_support.h"
#include "train/checkpoint.h"
#include "util/fs.h"

namespace {

namespace fs = std::filesystem;
using sq::test::error_of;

std::string fresh(const std::string& name) {
  const fs::path d = fs::temp_directory_path() / ("sq_import_" + std::to_string(::getpid())) / name;
  fs::remove_all(d);
  fs::create_directories(d);
  return d.string();
}

std::string file_bytes(const std::string& path) { return sq::read_text_file(path); }

// Every file of two directories, byte for byte.
void expect_same_files(const std::string& a, const std::string& b) {
  std::set<std::string> names;
  for (const auto& e : fs::directory_iterator(a)) names.insert(e.path().filename().string());
  std::set<std::string> other;
  for (const auto& e : fs::directory_iterator(b)) other.insert(e.path().filename().string());
  ASSERT_EQ(names, other);
  ASSERT_GT(names.size(), 10u);
  for (const auto& n : names) EXPECT_TRUE(file_bytes(a + "/" + n) == file_bytes(b + "/" + n)) << n << " differs";
}

// A binarized-mixed map: 4-bit weights and activations, a few layers binarized.
sq::BitWidthConfig binarized_mixed(const sq::ModelConfig& c) {
  const auto table = sq::LayerTable::build(c);
  nlohmann::json layers = nlohmann::json::object();
  for (int i : {3, 10, 17, 30, 44}) layers[std::to_string(i)] = {{"weight_bits", 1}};
  const nlohmann::json j = {{"format", sq::BitWidthConfig::kFormat},
                            {"default", {{"weight_bits", 4}, {"act_bits", 4}}},
                            {"layers", layers}};
  return sq::BitWidthConfig::from_json(j, table, "binarized mixed");
}

void expect_round_trip(const sq::BitWidthConfig& bits, const std::string& name) {
  SCOPED_TRACE(name);
  const sq::ModelConfig c = sq::test::small_config();
  sq::MobileURSONet m = sq::test::trained_like(bits, c);
  const std::string dir = fresh("round_trip_" + name);
  torch::NoGradGuard no_grad;
  sq::write_qonnx(sq::build_export_graph(*m), dir + "/model.onnx", false);

  sq::QonnxImport imported = sq::import_qonnx(dir + "/model.onnx");
  sq::save_checkpoint(dir + "/imported.pt", imported.model, imported.meta);
  sq::LoadedCheckpoint back = sq::load_checkpoint(dir + "/imported.pt");
  back.model->eval();
  EXPECT_EQ(back.meta.model.width_mult, c.width_mult);
  EXPECT_EQ(back.meta.model.ori_bins, c.ori_bins);
  EXPECT_EQ(back.meta.model.image_h, c.image_h);
  EXPECT_EQ(back.meta.model.image_w, c.image_w);
  const sq::LayerTable table = sq::LayerTable::build(c);
  const sq::BitWidthConfig back_bits = sq::BitWidthConfig::from_json(back.meta.bits, table, "back");
  for (const auto& l : table.layers()) EXPECT_EQ(back_bits.layer(l.index).weight_bits, bits.layer(l.index).weight_bits) << l.name;
  for (const auto& l : table.layers())
    if (l.role != sq::LayerRole::Project)
      EXPECT_EQ(back_bits.layer(l.index).act_bits, bits.layer(l.index).act_bits) << l.name;
  EXPECT_EQ(back_bits.input_bits(), bits.input_bits());
  EXPECT_EQ(back_bits.shared_act_bits(), bits.shared_act_bits());

  const auto images = sq::test::blob_images(6, c, 5);
  const sq::QuantTensor want = sq::ExactEvaluator(*m).codes(images);
  const sq::QuantTensor got = sq::ExactEvaluator(*back.model).codes(images);
  // Not a collapsed model: many distinct codes, and every image its own pose.
  EXPECT_GT(std::get<0>(torch::_unique(want.codes)).numel(), 8);
  EXPECT_TRUE(torch::equal(want.codes, got.codes));
  EXPECT_EQ(want.scale, got.scale);
  auto [ori_a, pos_a] = m->heads(sq::ExactEvaluator(*m).features(images));
  auto [ori_b, pos_b] = back.model->heads(sq::ExactEvaluator(*back.model).features(images));
  EXPECT_GT((pos_a[0] - pos_a[1]).abs().max().item<double>(), 1e-4);
  EXPECT_TRUE(torch::equal(pos_a, pos_b));
  EXPECT_TRUE(torch::equal(ori_a, ori_b));

  // The integer graph the imported checkpoint exports is the original's, byte for byte.
  fs::create_directories(dir + "/int_a");
  fs::create_directories(dir + "/int_b");
  sq::write_int_graph(sq::streamline(sq::build_export_graph(*m)), dir + "/int_a");
  sq::write_int_graph(sq::streamline(sq::build_export_graph(*back.model)), dir + "/int_b");
  expect_same_files(dir + "/int_a", dir + "/int_b");
}

TEST(QonnxImport, OwnExportOfThePaperMapImportsBackToTheSameCodesPosesAndIntegerGraph) {
  at::set_num_threads(1);
  const sq::ModelConfig c = sq::test::small_config();
  expect_round_trip(sq::test::bits_of("paper", c), "paper");
}

TEST(QonnxImport, OwnExportOfABinarizedMixedMapImportsBackToTheSameCodesPosesAndIntegerGraph) {
  at::set_num_threads(1);
  const sq::ModelConfig c = sq::test::small_config();
  expect_round_trip(binarized_mixed(c), "binarized");
}

TEST(QonnxImport, OwnExportOfAMixedMapKeepsEveryLayersBits) {
  at::set_num_threads(1);
  const sq::ModelConfig c = sq::test::small_config();
  expect_round_trip(sq::test::mixed_map(c), "mixed");
}

// The Brevitas-style graph of tests/import/brevitas_style.py in `dir`.
bool write_brevitas_style(const std::string& dir, const std::string& variant) {
  const auto r = sq::test::run_shell(std::string(SPACEQUANT_PYTHON) + " " + SPACEQUANT_SOURCE_DIR +
                                     "/tests/import/brevitas_style.py " + dir + " --variant " + variant);
  EXPECT_EQ(r.rc, 0) << r.output;
  return r.rc == 0;
}

bool have_python_onnx() {
  return sq::test::run_shell(std::string(SPACEQUANT_PYTHON) + " -c 'import onnx, numpy'").rc == 0;
}

torch::Tensor npy_tensor(const std::string& path) {
  const sq::NpyArray a = sq::read_npy(path);
  return torch::tensor(sq::npy_as_double(a), torch::kFloat64).reshape(a.shape);
}

// `tolerance`: the share of codes that may differ (0: none).
void expect_equals_numpy(const std::string& variant, double tolerance = 0) {
  SCOPED_TRACE(variant);
  const std::string dir = fresh("brevitas_" + variant);
  if (!write_brevitas_style(dir, variant)) return;
  sq::QonnxImport imported = sq::import_qonnx(dir + "/model.onnx");
  EXPECT_EQ(imported.meta.model.width_mult, 0.35);
  EXPECT_EQ(imported.meta.model.ori_bins, 3);
  EXPECT_EQ(imported.meta.model.image_h, 48);
  EXPECT_EQ(imported.meta.model.image_w, 64);
  torch::NoGradGuard no_grad;
  const auto images = npy_tensor(dir + "/images.npy").to(torch::kFloat32);
  const sq::QuantTensor got = sq::ExactEvaluator(*imported.model).codes(images);
  const auto want = npy_tensor(dir + "/codes.npy");
  ASSERT_EQ(got.codes.sizes(), want.sizes());
  EXPECT_GT(std::get<0>(torch::_unique(want)).numel(), 8);
  EXPECT_EQ(got.scale, std::stod(file_bytes(dir + "/scale.txt")));
  const int64_t differ = (got.codes.to(torch::kFloat64) != want).sum().item<int64_t>();
  EXPECT_LE(differ, tolerance * want.numel()) << "of " << want.numel() << " codes";
  // The heads run in float32 on the same codes: the NumPy float64 poses to float32 precision.
  auto [ori, pos] = imported.model->heads(sq::ExactEvaluator(*imported.model).features(images));
  const auto want_pos = npy_tensor(dir + "/pos.npy"), want_ori = npy_tensor(dir + "/ori.npy");
  EXPECT_GT((want_pos[0] - want_pos[1]).abs().max().item<double>(), 1e-3);
  EXPECT_LT((pos.to(torch::kFloat64) - want_pos).abs().max().item<double>(), 1e-4);
  EXPECT_LT((ori.to(torch::kFloat64) - want_ori).abs().max().item<double>(), 1e-4);
}

TEST(QonnxImport, ABrevitasStyleGraphImportsAndEqualsItsNumpyEvaluation) {
  at::set_num_threads(1);
  if (!have_python_onnx()) GTEST_SKIP() << "python3 with onnx and numpy is not available";
  expect_equals_numpy("plain");
}

TEST(QonnxImport, TheGraphAfterCleanupStyleRewritesStillImports) {
  at::set_num_threads(1);
  if (!have_python_onnx()) GTEST_SKIP() << "python3 with onnx and numpy is not available";
  expect_equals_numpy("cleanup");
}

// Batch norm folded into the convs' biases: imported as that bias after an identity batch
// norm whose 1 / sqrt(var + eps) is 1 to within 2^-24 (docs/import.md), so a code may
// differ only where a value lies that close to a rounding boundary.
TEST(QonnxImport, BatchNormFoldedIntoConvBiasesImports) {
  at::set_num_threads(1);
  if (!have_python_onnx()) GTEST_SKIP() << "python3 with onnx and numpy is not available";
  expect_equals_numpy("folded", 1e-3);
}

TEST(QonnxImport, BrevitasStyleQuantizersOutsideTheAcceptedFormsAreNamed) {
  if (!have_python_onnx()) GTEST_SKIP() << "python3 with onnx and numpy is not available";
  for (const auto& [variant, words] : std::vector<std::pair<std::string, std::vector<std::string>>>{
           {"zero-point", {"zero point 1", "allowed: 0", "Quant '"}},
           {"floor", {"rounding_mode 'FLOOR'", "allowed: ROUND", "Quant '"}},
           {"per-channel-act", {"per tensor", "Quant '"}}}) {
    const std::string dir = fresh("refused_" + variant);
    if (!write_brevitas_style(dir, variant)) continue;
    const std::string e = error_of([&] { sq::import_qonnx(dir + "/model.onnx"); });
    for (const auto& w : words) EXPECT_NE(e.find(w), std::string::npos) << variant << ": " << e;
  }
}

// spacequant's own export of the paper map, as ONNX protobuf to edit.
onnx::ModelProto own_export(const std::string& dir, bool backbone_only = false) {
  const sq::ModelConfig c = sq::test::small_config();
  sq::MobileURSONet m = sq::test::trained_like(sq::test::bits_of("paper", c), c);
  torch::NoGradGuard no_grad;
  onnx::ModelProto model;
  EXPECT_TRUE(model.ParseFromString(sq::qonnx_model_bytes(sq::build_export_graph(*m), backbone_only)));
  return model;
}

std::string import_error(const onnx::ModelProto& model, const std::string& dir, const sq::QonnxImportOptions& o = {}) {
  std::string bytes;
  model.SerializeToString(&bytes);
  sq::write_file_atomic(dir + "/edited.onnx", bytes);
  return error_of([&] { sq::import_qonnx(dir + "/edited.onnx", o); });
}

onnx::NodeProto* find_node(onnx::ModelProto& m, const std::string& op, int nth = 0) {
  for (auto& n : *m.mutable_graph()->mutable_node())
    if (n.op_type() == op && nth-- == 0) return &n;
  return nullptr;
}

onnx::TensorProto* find_init(onnx::ModelProto& m, const std::string& name) {
  for (auto& t : *m.mutable_graph()->mutable_initializer())
    if (t.name() == name) return &t;
  return nullptr;
}

// A float tensor made one value.
void set_scalar(onnx::TensorProto* t, float v) {
  ASSERT_NE(t, nullptr);
  t->clear_dims();
  t->clear_raw_data();
  t->clear_float_data();
  t->add_float_data(v);
}

TEST(QonnxImport, EveryRefusalNamesTheNodeAndWhatIsAllowed) {
  at::set_num_threads(1);
  const std::string dir = fresh("refusals");
  const onnx::ModelProto base = own_export(dir);
  {  // an unknown op where a ReLU is
    onnx::ModelProto m = base;
    onnx::NodeProto* relu = find_node(m, "Relu", 1);
    ASSERT_NE(relu, nullptr);
    relu->set_op_type("Sigmoid");
    const std::string e = import_error(m, dir);
    EXPECT_NE(e.find("Sigmoid '" + relu->name() + "'"), std::string::npos) << e;
  }
  {  // a rounding mode other than ROUND
    onnx::ModelProto m = base;
    onnx::NodeProto* q = find_node(m, "Quant", 3);
    for (auto& a : *q->mutable_attribute())
      if (a.name() == "rounding_mode") a.set_s("FLOOR");
    const std::string e = import_error(m, dir);
    EXPECT_NE(e.find("Quant '" + q->name() + "': rounding_mode 'FLOOR'"), std::string::npos) << e;
  }
  {  // weights without narrow range
    onnx::ModelProto m = base;
    onnx::NodeProto* q = nullptr;
    for (int i = 0; (q = find_node(m, "Quant", i)); ++i)
      if (q->name().find("weight_quant") != std::string::npos) break;
    ASSERT_NE(q, nullptr);
    for (auto& a : *q->mutable_attribute())
      if (a.name() == "narrow") a.set_i(0);
    const std::string e = import_error(m, dir);
    EXPECT_NE(e.find("Quant '" + q->name() + "': signed=1, narrow=0"), std::string::npos) << e;
  }
  {  // an asymmetric zero point
    onnx::ModelProto m = base;
    onnx::NodeProto* q = find_node(m, "Quant", 2);
    set_scalar(find_init(m, q->input(2)), 3.0f);
    const std::string e = import_error(m, dir);
    EXPECT_NE(e.find("zero point 3"), std::string::npos) << e;
  }
  {  // a topology that is not the backbone's: the first depthwise conv's group changed
    onnx::ModelProto m = base;
    onnx::NodeProto* conv = find_node(m, "Conv", 1);
    for (auto& a : *conv->mutable_attribute())
      if (a.name() == "group") a.set_i(1);
    const std::string e = import_error(m, dir);
    EXPECT_NE(e.find("Conv '" + conv->name() + "'"), std::string::npos) << e;
  }
  {  // a layer removed: no MobileNetV2 has these convolutions
    onnx::ModelProto m = base;
    onnx::NodeProto* conv = find_node(m, "Conv", 5);
    onnx::TensorProto* w = find_init(m, conv->name() + ".weight");
    ASSERT_NE(w, nullptr);
    const int64_t inner = w->dims(1) * w->dims(2) * w->dims(3);
    w->set_dims(0, w->dims(0) + 8);  // 8 more output channels, their weights 0
    if (!w->raw_data().empty())
      w->mutable_raw_data()->append(static_cast<size_t>(8 * inner * sizeof(float)), '\0');
    else
      for (int64_t i = 0; i < 8 * inner; ++i) w->add_float_data(0.0f);
    const std::string e = import_error(m, dir);
    EXPECT_NE(e.find("not a Mobile-URSONet (MobileNetV2) backbone"), std::string::npos) << e;
  }
  {  // a residual Add whose inputs are quantized on different scales
    onnx::ModelProto m = base;
    onnx::NodeProto* q = nullptr;
    for (int i = 0; (q = find_node(m, "Quant", i)); ++i)
      if (q->name().size() > 5 && q->name().compare(q->name().size() - 5, 5, ".proj") == 0) break;
    ASSERT_NE(q, nullptr);
    onnx::TensorProto* other = m.mutable_graph()->add_initializer();
    *other = *find_init(m, q->input(1));
    other->set_name("other_scale");
    set_scalar(other, 0.37f);
    q->set_input(1, "other_scale");
    const std::string e = import_error(m, dir);
    EXPECT_NE(e.find("are quantized differently"), std::string::npos) << e;
    EXPECT_NE(e.find("Quant '" + q->name() + "'"), std::string::npos) << e;
  }
  {  // two residual-path quantizers with different bit widths
    onnx::ModelProto m = base;
    set_scalar(find_init(m, "features.2.shared_quant.bitwidth"), 6.0f);
    const std::string e = import_error(m, dir);
    EXPECT_NE(e.find("the residual path's quantizers"), std::string::npos) << e;
  }
  {  // a signed quantizer made unsigned
    onnx::ModelProto m = base;
    onnx::NodeProto* q = nullptr;
    for (int i = 0; (q = find_node(m, "Quant", i)); ++i)
      if (q->name() == "features.2.shared_quant") break;
    ASSERT_NE(q, nullptr);
    for (auto& a : *q->mutable_attribute())
      if (a.name() == "signed") a.set_i(0);
    const std::string e = import_error(m, dir);
    EXPECT_NE(e.find("Quant 'features.2.shared_quant' is unsigned"), std::string::npos) << e;
  }
  {  // a conv's stride
    onnx::ModelProto m = base;
    onnx::NodeProto* conv = find_node(m, "Conv", 0);
    for (auto& a : *conv->mutable_attribute())
      if (a.name() == "strides") {
        a.clear_ints();
        a.add_ints(1);
        a.add_ints(1);
      }
    const std::string e = import_error(m, dir);
    EXPECT_NE(e.find("Conv '" + conv->name() + "': strides [1, 1]"), std::string::npos) << e;
  }
  {  // a batch norm epsilon other than the model's
    onnx::ModelProto m = base;
    onnx::NodeProto* bn = find_node(m, "BatchNormalization", 4);
    for (auto& a : *bn->mutable_attribute())
      if (a.name() == "epsilon") a.set_f(1e-3f);
    const std::string e = import_error(m, dir);
    EXPECT_NE(e.find("BatchNormalization '" + bn->name() + "': epsilon"), std::string::npos) << e;
  }
  {  // --heads for a graph that has its own
    sq::QonnxImportOptions o;
    o.heads = dir + "/any.pt";
    const std::string e = import_error(base, dir, o);
    EXPECT_NE(e.find("--heads and --backbone-only are for a graph without them"), std::string::npos) << e;
  }
  {  // a batch norm in training mode
    onnx::ModelProto m = base;
    onnx::NodeProto* bn = find_node(m, "BatchNormalization", 2);
    auto* a = bn->add_attribute();
    a->set_name("training_mode");
    a->set_type(onnx::AttributeProto::INT);
    a->set_i(1);
    const std::string e = import_error(m, dir);
    EXPECT_NE(e.find("BatchNormalization '" + bn->name() + "': a training-mode batch norm"), std::string::npos) << e;
  }
  {  // a double scale that float32 cannot hold
    onnx::ModelProto m = base;
    onnx::TensorProto* s = find_init(m, find_node(m, "Quant", 2)->input(1));
    ASSERT_NE(s, nullptr);
    s->clear_raw_data();
    s->clear_float_data();
    s->set_data_type(onnx::TensorProto::DOUBLE);
    s->add_double_data(0.1);
    const std::string e = import_error(m, dir);
    EXPECT_NE(e.find("which float32 (spacequant's parameters) cannot hold exactly"), std::string::npos) << e;
  }
  {  // a conv bias before a batch norm: taken where running_mean - bias is exact, else refused
    onnx::ModelProto m = base;
    onnx::NodeProto* conv = find_node(m, "Conv", 3);
    onnx::TensorProto* w = find_init(m, conv->name() + ".weight");
    ASSERT_NE(w, nullptr);
    onnx::TensorProto* bias = m.mutable_graph()->add_initializer();
    bias->set_name("conv_bias");
    bias->set_data_type(onnx::TensorProto::FLOAT);
    bias->add_dims(w->dims(0));
    for (int64_t i = 0; i < w->dims(0); ++i) bias->add_float_data(0.0f);
    conv->add_input("conv_bias");
    std::string bytes;
    m.SerializeToString(&bytes);
    sq::write_file_atomic(dir + "/zero_bias.onnx", bytes);
    EXPECT_NO_THROW(sq::import_qonnx(dir + "/zero_bias.onnx"));
    for (int64_t i = 0; i < w->dims(0); ++i) bias->set_float_data(static_cast<int>(i), 0.1f);
    const std::string e = import_error(m, dir);
    EXPECT_NE(e.find("Conv '" + conv->name() + "' has a bias before"), std::string::npos) << e;
  }
  {  // the heads' Flatten as a Reshape: a row of features per image, else refused
    onnx::ModelProto m = base;
    onnx::NodeProto* flat = find_node(m, "Flatten", 0);
    ASSERT_NE(flat, nullptr);
    flat->set_op_type("Reshape");
    flat->clear_attribute();
    onnx::TensorProto* shape = m.mutable_graph()->add_initializer();
    shape->set_name("rows");
    shape->set_data_type(onnx::TensorProto::INT64);
    shape->add_dims(2);
    shape->add_int64_data(-1);
    shape->add_int64_data(1280);
    flat->add_input("rows");
    std::string bytes;
    m.SerializeToString(&bytes);
    sq::write_file_atomic(dir + "/reshape.onnx", bytes);
    EXPECT_NO_THROW(sq::import_qonnx(dir + "/reshape.onnx"));
    shape->set_int64_data(1, 640);
    const std::string e = import_error(m, dir);
    EXPECT_NE(e.find("Reshape '" + flat->name() + "' makes rows of 640 features"), std::string::npos) << e;
  }
  {  // an extra op hanging off the graph
    onnx::ModelProto m = base;
    onnx::NodeProto* extra = m.mutable_graph()->add_node();
    extra->set_op_type("Softmax");
    extra->set_name("extra_softmax");
    extra->add_input("ori_logits");
    extra->add_output("probabilities");
    const std::string e = import_error(m, dir);
    EXPECT_NE(e.find("Softmax 'extra_softmax' is not part of"), std::string::npos) << e;
  }
  {  // no heads, and none given
    const onnx::ModelProto backbone = own_export(dir, true);
    const std::string e = import_error(backbone, dir);
    EXPECT_NE(e.find("has no heads"), std::string::npos) << e;
    EXPECT_NE(e.find("--heads CKPT"), std::string::npos) << e;
    sq::QonnxImportOptions o;
    o.allow_missing_heads = true;
    std::string bytes;
    backbone.SerializeToString(&bytes);
    sq::write_file_atomic(dir + "/backbone.onnx", bytes);
    const sq::QonnxImport imported = sq::import_qonnx(dir + "/backbone.onnx", o);
    EXPECT_EQ(imported.meta.train_state.at("imported").at("heads"), "missing");
  }
}

TEST(QonnxImport, ABackboneOnlyGraphTakesTheHeadsOfACheckpoint) {
  at::set_num_threads(1);
  const std::string dir = fresh("heads");
  const sq::ModelConfig c = sq::test::small_config();
  const sq::BitWidthConfig bits = sq::test::bits_of("paper", c);
  sq::MobileURSONet m = sq::test::trained_like(bits, c);
  sq::CheckpointMeta meta;
  meta.model = c;
  meta.bits = bits.to_json();
  sq::save_checkpoint(dir + "/heads.pt", m, meta);
  torch::NoGradGuard no_grad;
  sq::write_qonnx(sq::build_export_graph(*m), dir + "/backbone.onnx", true);
  sq::QonnxImportOptions o;
  o.heads = dir + "/heads.pt";
  sq::QonnxImport imported = sq::import_qonnx(dir + "/backbone.onnx", o);
  EXPECT_EQ(imported.meta.model.ori_bins, c.ori_bins);
  EXPECT_EQ(imported.meta.train_state.at("imported").at("heads"), "checkpoint " + o.heads);
  const auto images = sq::test::blob_images(4, c, 8);
  auto [ori_a, pos_a] = m->heads(sq::ExactEvaluator(*m).features(images));
  auto [ori_b, pos_b] = imported.model->heads(sq::ExactEvaluator(*imported.model).features(images));
  EXPECT_GT((pos_a[0] - pos_a[1]).abs().max().item<double>(), 1e-4);
  EXPECT_TRUE(torch::equal(pos_a, pos_b));
  EXPECT_TRUE(torch::equal(ori_a, ori_b));
}

TEST(ImportCli, QonnxWritesACheckpointThatExportsAndNamesABadFile) {
  const std::string dir = fresh("cli");
  {
    const sq::ModelConfig c = sq::test::small_config();
    sq::MobileURSONet m = sq::test::trained_like(sq::test::bits_of("paper", c), c);
    torch::NoGradGuard no_grad;
    sq::write_qonnx(sq::build_export_graph(*m), dir + "/model.onnx", false);
  }
  auto r = sq::test::run_cli("import --qonnx " + dir + "/model.onnx --out " + dir + "/imported.pt --threads 1");
  ASSERT_EQ(r.rc, 0) << r.output;
  EXPECT_NE(r.output.find("width 0.5, 4 ori bins, 64x80, quantized"), std::string::npos) << r.output;
  r = sq::test::run_cli("export --checkpoint " + dir + "/imported.pt --out " + dir + "/export --format int,qonnx");
  ASSERT_EQ(r.rc, 0) << r.output;
  r = sq::test::run_cli("import --qonnx " + dir + "/missing.onnx --out " + dir + "/x.pt");
  EXPECT_NE(r.rc, 0);
  EXPECT_NE(r.output.find("missing.onnx' does not exist"), std::string::npos) << r.output;
  r = sq::test::run_cli("import --qonnx " + dir + "/model.onnx --out " + dir + "/y.pt --width-mult 0.5");
  EXPECT_NE(r.rc, 0);
  EXPECT_NE(r.output.find("--width-mult is for --torch"), std::string::npos) << r.output;
}

}  // namespace
