// The images of a dataset split as an export sees them: at the export's input size
// (DIR/export.json "image_size"), preprocessed as eval feeds them, from the split of the
// exported checkpoint's run (its split.json, else the dataset's default split). csim and
// seu run the exported design on these.
#pragma once

#include <string>

#include "data/loader.h"

namespace sq {

// Up to `count` images with their labels (Batch q, t; zeros when unlabeled). `who`
// starts the error messages ("csim", "seu").
Batch export_split_batch(const std::string& data, const std::string& export_dir, const std::string& split, int count,
                         const std::string& who);

}  // namespace sq
