// The device a run computes on, from its name on the command line.
#pragma once

#include <torch/types.h>

#include <string>

namespace sq {

// "cpu", "cuda", "cuda:1"; errors when the device is unknown or unavailable.
torch::Device parse_device(const std::string& name);

}  // namespace sq
