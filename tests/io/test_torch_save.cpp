// torch.save's format, written and read without Python or TorchScript: a round trip keeps
// every value, PyTorch opens what is written with weights_only=True, and the unpickler
// refuses what a dict of tensors does not need.
#include <caffe2/serialize/inline_container.h>
#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <torch/torch.h>

#include <fstream>
#include <string>

#include "models/helpers.h"
#include "io/torch_save.h"
#include "util/error.h"
#include "util/fs.h"

using ::testing::HasSubstr;
using namespace std::string_literals;

namespace {

sq::TorchDict sample() {
  sq::TorchDict d;
  d.tensors["w"] = torch::arange(12, torch::kFloat).reshape({3, 4}) * 0.25;
  d.tensors["view"] = torch::arange(12, torch::kFloat).reshape({3, 4}).t();  // not contiguous
  d.tensors["scalar"] = torch::tensor(7.5, torch::kDouble);
  d.tensors["empty"] = torch::empty({0, 3});
  d.tensors["ids"] = torch::tensor({int64_t(-3), int64_t(70000), int64_t(1) << 40}, torch::kLong);
  d.tensors["bytes"] = torch::tensor({0, 255, 7}, torch::kUInt8);
  d.strings["meta"] = "{\"a\": 1, \"text\": \"\xc3\xa9\"}";
  d.dicts["model"].tensors["features.0.weight"] = torch::randn({2, 3, 3, 3});
  d.dicts["model"].dicts["deeper"].strings["x"] = "y";
  return d;
}

void expect_same(const sq::TorchDict& a, const sq::TorchDict& b) {
  ASSERT_EQ(a.tensors.size(), b.tensors.size());
  for (const auto& [k, t] : a.tensors) {
    ASSERT_TRUE(b.tensors.count(k)) << k;
    const torch::Tensor& u = b.tensors.at(k);
    EXPECT_EQ(t.scalar_type(), u.scalar_type()) << k;
    EXPECT_EQ(t.sizes(), u.sizes()) << k;
    EXPECT_TRUE(torch::equal(t, u)) << k;
  }
  EXPECT_EQ(a.strings, b.strings);
  ASSERT_EQ(a.dicts.size(), b.dicts.size());
  for (const auto& [k, sub] : a.dicts) {
    ASSERT_TRUE(b.dicts.count(k)) << k;
    expect_same(sub, b.dicts.at(k));
  }
}

// A zip holding `pickle` as data.pkl and one 16-byte storage "0".
std::string archive_with(const std::string& pickle) {
  std::string bytes;
  caffe2::serialize::PyTorchStreamWriter writer([&bytes](const void* data, size_t n) {
    bytes.append(static_cast<const char*>(data), n);
    return n;
  });
  writer.writeRecord("data.pkl", pickle.data(), pickle.size());
  const std::string storage(16, '\x01');
  writer.writeRecord("data/0", storage.data(), storage.size());
  writer.writeEndOfFile();
  return bytes;
}

std::string refusal(const std::string& pickle, bool libtorch_modules = false) {
  sq::TorchReadOptions o;
  o.libtorch_modules = libtorch_modules;
  return sq::test::error_of([&] { sq::read_torch_dict_bytes(archive_with(pickle), "crafted.pt", o); });
}

}  // namespace

TEST(TorchSave, RoundTripKeepsEveryValue) {
  const sq::TorchDict d = sample();
  const std::string path = sq::test::temp_dir("torch_save_rt") + "/d.pt";
  sq::write_torch_dict(path, d);
  const sq::TorchDict back = sq::read_torch_dict(path);
  expect_same(d, back);
  EXPECT_TRUE(back.others.empty());
  EXPECT_TRUE(back.tensors.at("view").is_contiguous());
  // Nested dicts flatten to the names a state dict uses.
  const auto flat = back.flat_tensors();
  EXPECT_TRUE(flat.count("model.features.0.weight"));
  ASSERT_NE(back.dict_at("model.deeper"), nullptr);
  EXPECT_EQ(back.dict_at("model.deeper")->strings.at("x"), "y");
  EXPECT_EQ(back.dict_at("model.absent"), nullptr);
  // The same bytes from memory.
  expect_same(d, sq::read_torch_dict_bytes(sq::torch_dict_bytes(d), "memory"));
}

TEST(TorchSave, PyTorchLoadsItWithWeightsOnly) {
  SQ_REQUIRE_TORCH_REFERENCE();
  const sq::TorchDict d = sample();
  const std::string dir = sq::test::temp_dir("torch_save_py");
  sq::write_torch_dict(dir + "/d.pt", d);
  const std::string script =
      "import sys, torch\n"
      "d = torch.load(sys.argv[1], weights_only=True)\n"
      "w = d['w']; v = d['view']; i = d['ids']\n"
      "print('keys', ','.join(sorted(d)))\n"
      "print('w', w.dtype, tuple(w.shape), float(w.sum()))\n"
      "print('view', float(v[0, 2]), float(v[3, 1]))\n"
      "print('ids', i.tolist(), d['bytes'].tolist(), float(d['scalar']), tuple(d['empty'].shape))\n"
      "print('meta', d['meta'], d['model']['deeper']['x'], tuple(d['model']['features.0.weight'].shape))\n";
  std::ofstream(dir + "/load.py") << script;
  const auto r = sq::test::run_shell(std::string(SPACEQUANT_PYTHON) + " " + dir + "/load.py " + dir + "/d.pt");
  ASSERT_EQ(r.rc, 0) << r.output;
  EXPECT_THAT(r.output, HasSubstr("keys bytes,empty,ids,meta,model,scalar,view,w"));
  EXPECT_THAT(r.output, HasSubstr("w torch.float32 (3, 4) 16.5"));  // 0.25 * (0 + ... + 11)
  EXPECT_THAT(r.output, HasSubstr("view 8.0 7.0"));  // view[i][j] = 4 j + i
  EXPECT_THAT(r.output, HasSubstr("ids [-3, 70000, 1099511627776] [0, 255, 7] 7.5 (0, 3)"));
  EXPECT_THAT(r.output, HasSubstr("meta {\"a\": 1, \"text\": \"\xc3\xa9\"} y (2, 3, 3, 3)"));
}

TEST(TorchSave, UnpicklerRefusesWhatADictOfTensorsDoesNotNeed) {
  const std::string proto = "\x80\x02"s;
  EXPECT_NO_THROW(sq::read_torch_dict_bytes(archive_with(proto + "}X\x01\0\0\0aX\x01\0\0\0b"s + "s."s), "ok.pt"s));
  // A string length past the end, an unknown opcode, no STOP.
  EXPECT_THAT(refusal(proto + "X\xff\xff\xff\x7f"s + "."s), HasSubstr("truncated pickle"s));
  EXPECT_THAT(refusal(proto + "\xfe."s), HasSubstr("unsupported pickle opcode 0xfe"s));
  EXPECT_THAT(refusal(proto + "}"s), HasSubstr("without STOP"s));
  // Code: any global outside the tensor rebuilders is refused, os.system first of all.
  EXPECT_THAT(refusal(proto + "cos\nsystem\nX\x02\0\0\0lsR."s), HasSubstr("'os.system' is refused"s));
  // libtorch archive modules only where asked for, and then as dicts.
  const std::string module = proto + "c__torch__.___torch_mangle_3\nModule\n)\x81}X\x01\0\0\0kX\x01\0\0\0vsb"s;
  EXPECT_THAT(refusal("}X\x01\0\0\0m"s + module.substr(2) + "s."s, false), HasSubstr("is refused"s));
  sq::TorchReadOptions o;
  o.libtorch_modules = true;
  const sq::TorchDict d = sq::read_torch_dict_bytes(archive_with(proto + "}X\x01\0\0\0m"s + module.substr(2) + "s."s), "m.pt"s, o);
  ASSERT_NE(d.dict_at("m"s), nullptr);
  EXPECT_EQ(d.dict_at("m"s)->strings.at("k"s), "v"s);
  EXPECT_THAT(refusal(proto + "c__torch__.evil\nModule\n)\x81."s, true), HasSubstr("is refused"s));
  // A dict that contains itself through the memo.
  EXPECT_THAT(refusal(proto + "}q\x01X\x01\0\0\0ah\x01s."s), HasSubstr("contains itself"s));
  // A storage claiming more elements than its record holds (16 bytes: 4 floats).
  const std::string tensor = "ctorch._utils\n_rebuild_tensor_v2\n((X\x07\0\0\0storagectorch\nFloatStorage\nX\x01\0\0\0"s "0"s
                             "X\x03\0\0\0cpuK\x05tQK\0(K\x05t(K\x01t\x89)tR"s;
  EXPECT_THAT(refusal(proto + "}X\x01\0\0\0t"s + tensor + "s."s), HasSubstr("5 elements of 4 bytes claimed"s));
  const std::string fits = tensor.substr(0, tensor.find("K\x05tQ"s)) + "K\x04tQK\0(K\x04t(K\x01t\x89)tR"s;
  const sq::TorchDict t = sq::read_torch_dict_bytes(archive_with(proto + "}X\x01\0\0\0t"s + fits + "s."s), "t.pt"s);
  EXPECT_EQ(t.tensors.at("t"s).numel(), 4);
}
