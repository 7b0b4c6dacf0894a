// PyTorch interop: reads `torch.save(state_dict)` files (zip format) without Python and
// loads them into a module by name.
//
// libtorch 1.13's torch::pickle_load turns collections.OrderedDict (what state_dict()
// returns) into None, and its TorchScript loader is not bounded against hostile input, so
// the archive is read by models/torch_save's own unpickler.
#pragma once

#include <torch/types.h>

#include <map>
#include <string>
#include <vector>

namespace torch::nn {
class Module;
}

namespace sq {

using StateDict = std::map<std::string, torch::Tensor>;

// Throws naming the file when it is not a readable torch.save zip of a dict of tensors.
StateDict read_torch_state_dict(const std::string& path);

struct LoadReport {
  std::vector<std::string> loaded, missing, unexpected;
};

// Copies tensors into the module's parameters and buffers by name. Unless `partial`,
// a missing, unexpected or mis-shaped key is an error naming the key (and both shapes).
// With `partial`, missing and unexpected keys are reported; mis-shaped is always an error.
LoadReport load_state_dict(torch::nn::Module& module, const StateDict& sd, bool partial,
                           const std::string& source);

// Throws naming the first unexpected, then the first missing keys of a load, if any.
void require_complete(const LoadReport& report, const std::string& source);

}  // namespace sq
