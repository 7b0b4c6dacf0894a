// torch.save's zip format, read and written without Python and without TorchScript.
//
// A file holds `data.pkl` (a protocol-2 pickle), `byteorder` and one record `data/<key>`
// per storage. The reader interprets the small pickle subset torch.save emits for dicts of
// tensors, with its own bounded unpickler: every opcode and global beyond that subset is
// refused, every claimed length is checked against the bytes present, storage keys are
// plain names inside the archive. The writer emits the same subset, so PyTorch opens a
// written file with `torch.load(f, weights_only=True)`.
#pragma once

#include <torch/types.h>

#include <map>
#include <string>

namespace sq {

// A dict as torch.save writes one: tensors, strings and nested dicts under string keys.
struct TorchDict {
  std::map<std::string, torch::Tensor> tensors;
  std::map<std::string, std::string> strings;
  std::map<std::string, TorchDict> dicts;
  std::map<std::string, std::string> others;  // read only: keys of other values -> Python type name

  bool empty() const { return tensors.empty() && strings.empty() && dicts.empty() && others.empty(); }
  // The nested dict at "a.b" (a path of keys joined by '.'), or nullptr.
  const TorchDict* dict_at(const std::string& dotted) const;
  // Every tensor below this dict, keys joined by '.' ("features.0.weight").
  std::map<std::string, torch::Tensor> flat_tensors() const;
};

struct TorchReadOptions {
  std::string what = "PyTorch file";  // how errors name the file ("checkpoint", ...)
  // libtorch's own archives (torch::serialize::OutputArchive, spacequant checkpoints
  // before format 2) pickle `__torch__.Module` objects whose state is a dict: with this
  // set they are read as dicts; otherwise such a global is refused like any other.
  bool libtorch_modules = false;
};

// Throws sq::Error naming the file when it is not a readable torch.save zip whose
// pickle is a dict. Tensors are copied out of the archive (CPU, contiguous or views).
TorchDict read_torch_dict(const std::string& path, const TorchReadOptions& options = {});
// The same for an archive held in memory; `name` is what errors call it.
TorchDict read_torch_dict_bytes(const std::string& bytes, const std::string& name,
                                const TorchReadOptions& options = {});

// The whole file as torch.save writes it (every tensor as its own contiguous CPU
// storage), atomically (temp file + rename). A key used twice across tensors, strings
// and dicts is an error.
std::string torch_dict_bytes(const TorchDict& dict);
void write_torch_dict(const std::string& path, const TorchDict& dict);

}  // namespace sq
