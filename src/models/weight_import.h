// Importing PyTorch weights into Mobile-URSONet: a torchvision MobileNetV2 state dict
// (features.*, plus classifier.* which is ignored: the ImageNet backbone, heads stay at
// their initialization) or a whole Mobile-URSONet (features.*, pos.*, ori.*).
#pragma once

#include <string>
#include <vector>

#include "models/state_dict.h"
#include "models/ursonet.h"

namespace sq {

struct ImportReport {
  LoadReport load;
  std::vector<std::string> ignored;  // torchvision's classifier.* keys
  bool heads_from_file = false;      // the file had pos.* / ori.* keys
};

// N of the file's orientation head (ori.1.weight is [N^3, C]); 0 when the file has none.
// Throws naming the key when its row count is not a cube.
int ori_bins_in_state_dict(const StateDict& sd, const std::string& source);

// Loads `sd` into `model`. A file without any head keys is a backbone: its missing
// pos.* / ori.* are expected. Otherwise as load_state_dict: unknown, missing or
// mis-shaped keys are errors naming the key unless `partial` (mis-shaped always is).
ImportReport import_state_dict(MobileURSONet& model, const StateDict& sd, bool partial,
                               const std::string& source);

}  // namespace sq
