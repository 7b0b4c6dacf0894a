// Multi-threaded prefetching loader: worker threads decode, augment and convert
// samples into batches ahead of the consumer. Deterministic: the order of an epoch
// and every augmentation draw depend only on (seed, epoch, sample index), never on
// thread timing, so a resumed run sees exactly the batches of an uninterrupted one.
#pragma once

#include <torch/types.h>

#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "data/augment.h"
#include "data/dataset.h"
#include "data/preprocess.h"

namespace sq {

struct Batch {
  torch::Tensor images;  // [B, 3, H, W] float32 in [0, 1]
  torch::Tensor q;       // [B, 4] float32, scalar first (zeros when unlabeled)
  torch::Tensor t;       // [B, 3] float32, metres
  std::vector<std::string> filenames;
};

struct LoaderOptions {
  int batch_size = 8;
  ImageSize image_size;
  bool shuffle = false;
  bool augment = false;
  AugmentOptions augment_options;
  int workers = -1;  // decoding threads; -1 = from the process's CPUs, 0 = in the calling thread
  int prefetch = 4;  // batches decoded ahead
  uint64_t seed = 0;
  bool drop_last = false;
  // Data parallel: this process's part of each global batch of batch_size * shards
  // samples (one process with the global batch reads the same order); needs drop_last.
  int shard = 0, shards = 1;
};

class DataLoader {
 public:
  DataLoader(std::vector<Sample> samples, Camera camera, LoaderOptions options);
  ~DataLoader();
  DataLoader(const DataLoader&) = delete;
  DataLoader& operator=(const DataLoader&) = delete;

  // Starts (or restarts) epoch `epoch`: fixes its order and augmentation seeds.
  void start_epoch(int epoch);
  // Next batch of the current epoch; false when the epoch is exhausted.
  bool next(Batch& out);
  int64_t batches_per_epoch() const;
  size_t size() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace sq
