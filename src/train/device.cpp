#include "train/device.h"

#include <torch/torch.h>

#include "util/error.h"

namespace sq {

torch::Device parse_device(const std::string& name) {
  torch::Device d(torch::kCPU);
  try {
    d = torch::Device(name);
  } catch (const c10::Error&) {
    SQ_FAIL("--device '" << name << "' is not a device; allowed: cpu, cuda, cuda:N");
  }
  SQ_CHECK(!d.is_cuda() || torch::cuda::is_available(),
           "--device " << name << ": this libtorch build has no usable CUDA device"
                       << " (build against an official CUDA libtorch with -DCMAKE_PREFIX_PATH=...)");
  return d;
}

}  // namespace sq
