// Data-parallel training over libtorch's own distributed engine, c10d: a TCPStore for
// the rendezvous (at MASTER_ADDR:MASTER_PORT, served by rank 0) and ProcessGroupGloo
// (CPU) or ProcessGroupNCCL (CUDA, where the libtorch build has it). Launched by
// torchrun or srun (train/dist_env.h); without their variables the world has one process
// and every operation here is the identity, so single-process runs are unchanged.
//
// Semantics are DDP's (torch.nn.parallel.DistributedDataParallel): parameters and buffers
// broadcast from rank 0, gradients averaged in buckets launched from gradient hooks
// while the backward still runs, buckets launched in one fixed order on every rank.
//
// Faults: every collective that fails (a peer closed its connection, or nothing arrived
// within --dist-timeout) becomes an error naming the rank that stopped, found from the
// heartbeats every rank writes into the store each second.
#pragma once

#include <torch/types.h>

#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "train/dist_env.h"

namespace sq {

struct DistOptions {
  std::string backend;    // "gloo", "nccl"; "" = nccl on a CUDA device, gloo on the CPU
  int timeout_s = 1800;   // a collective or the rendezvous waiting longer fails (PyTorch's default)
};

class Distributed {
 public:
  // This process's group: joined at the first call (later calls return it; their options
  // must agree). Errors name the variable, the backend or the unreachable master.
  static Distributed& instance(const DistOptions& options = {}, const std::string& device = "cpu");
  ~Distributed();
  Distributed(const Distributed&) = delete;
  Distributed& operator=(const Distributed&) = delete;

  const DistEnv& env() const;
  int rank() const { return env().rank; }
  int world_size() const { return env().world_size; }
  bool active() const { return env().world_size > 1; }
  const std::string& backend() const;  // "none" when not active

  // Blocking collectives (in place); `what` names the operation in errors.
  void all_reduce_sum(torch::Tensor& t, const char* what = "all-reduce");
  std::vector<double> all_reduce_sum(std::vector<double> values, const char* what = "all-reduce");
  // Rank `root`'s values into every rank's tensors, in one message (flattened per dtype).
  void broadcast(const std::vector<torch::Tensor>& tensors, int root = 0, const char* what = "broadcast");
  void barrier(const char* what = "barrier");

  // Asynchronous all-reduce (sum) of a contiguous tensor, for GradientReducer.
  class Pending;
  std::shared_ptr<Pending> all_reduce_async(torch::Tensor t);
  void wait(Pending& p, const char* what);

  // Sum over ranks that autograd sees through: forward sums x over every rank, backward
  // sums the incoming gradients (as SyncBatchNorm's reduction): the gradient of a loss
  // of the whole global batch, once DDP averages each rank's gradients.
  torch::Tensor differentiable_sum(const torch::Tensor& x);

  // Throws the error of a failed collective, naming the rank(s) that stopped.
  [[noreturn]] void fail(const std::string& what, const std::string& detail);

 private:
  Distributed(const DistEnv& env, const DistOptions& options, const std::string& device);
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

// DDP's gradient averaging: parameters in buckets (in reverse registration order, about
// the order the backward produces them), each bucket all-reduced as soon as its last
// gradient arrived and every bucket before it was launched; finish() waits, divides by
// the world size and writes the averages into .grad. A parameter without a gradient
// counts as zero, as in DDP with find_unused_parameters.
class GradientReducer {
 public:
  GradientReducer(Distributed& dist, std::vector<torch::Tensor> params, int64_t bucket_bytes = 1 << 20);
  ~GradientReducer();
  GradientReducer(const GradientReducer&) = delete;
  GradientReducer& operator=(const GradientReducer&) = delete;

  // After backward(), before the optimizer's step.
  void finish();

  int buckets() const;
  int64_t bytes_per_step() const;  // gradient bytes all-reduced each step
  double wait_seconds() const;     // time finish() spent waiting, summed (communication not hidden)
  int64_t steps() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace sq
