#include "train/distributed.h"

#include <torch/torch.h>

#if __has_include(<gloo/context.h>)
#ifndef USE_C10D_GLOO
#define USE_C10D_GLOO 1  // the header is compiled only with it; libtorch_cpu has the code
#endif
#define SQ_HAVE_GLOO 1
#include <torch/csrc/distributed/c10d/ProcessGroupGloo.hpp>
#endif
#ifdef USE_C10D_NCCL
#include <torch/csrc/distributed/c10d/ProcessGroupNCCL.hpp>
#endif
#include <torch/csrc/distributed/c10d/PrefixStore.hpp>
#include <torch/csrc/distributed/c10d/ProcessGroup.hpp>
#include <torch/csrc/distributed/c10d/TCPStore.hpp>

#include <atomic>
#include <chrono>
#include <cstdio>
#include <map>
#include <mutex>
#include <sstream>
#include <thread>

#include "util/error.h"

namespace sq {

namespace {

using Clock = std::chrono::steady_clock;
constexpr auto kHeartbeat = std::chrono::milliseconds(1000);
constexpr auto kHeartbeatWindow = std::chrono::milliseconds(3500);  // > 3 beats: a rank that stopped


c10::intrusive_ptr<c10d::TCPStore> connect_store(const DistEnv& env, bool server, std::chrono::milliseconds timeout) {
  c10d::TCPStoreOptions o;
  o.port = static_cast<std::uint16_t>(env.master_port);
  o.isServer = server;
  o.numWorkers = server ? c10::optional<std::size_t>(env.world_size) : c10::nullopt;
  o.waitWorkers = false;
  o.timeout = timeout;
  return c10::make_intrusive<c10d::TCPStore>(env.master_addr, o);
}

}  // namespace

class Distributed::Pending {
 public:
  c10::intrusive_ptr<c10d::Work> work;
  torch::Tensor tensor;
};

struct Distributed::Impl {
  DistEnv env;
  DistOptions options;
  std::string backend = "none";
  std::string gloo_address;  // what Gloo bound to, for the start line
  torch::Device comm_device = torch::kCPU;  // NCCL reduces on this rank's GPU
  c10::intrusive_ptr<c10d::TCPStore> store;
  c10::intrusive_ptr<c10d::ProcessGroup> pg;
  std::thread heartbeat;
  std::atomic<bool> stop{false};
  bool failed = false;
  std::string key_prefix = "sq/";  // of the heartbeat keys

  std::string heartbeat_key(int rank) const { return key_prefix + "heartbeat/" + std::to_string(rank); }

  std::chrono::milliseconds timeout() const { return std::chrono::milliseconds(1000LL * options.timeout_s); }

  void beat() {
    // Its own connection: the store's client socket is not shared across threads.
    c10::intrusive_ptr<c10d::TCPStore> s;
    try {
      s = connect_store(env, false, timeout());
    } catch (const std::exception&) {
      return;
    }
    while (!stop) {
      try {
        s->add(heartbeat_key(env.rank), 1);
      } catch (const std::exception&) {
        return;  // the store is gone (rank 0 exited): the next collective says so
      }
      for (auto t0 = Clock::now(); !stop && Clock::now() - t0 < kHeartbeat;)
        std::this_thread::sleep_for(std::chrono::milliseconds(50));
    }
  }

  // Which ranks stopped: their heartbeat counters did not move within the window.
  std::string stopped_ranks() {
    try {
      auto s = connect_store(env, false, std::chrono::milliseconds(5000));
      std::vector<int64_t> before(env.world_size);
      for (int r = 0; r < env.world_size; ++r) before[r] = s->add(heartbeat_key(r), 0);
      std::this_thread::sleep_for(kHeartbeatWindow);
      std::ostringstream os;
      int n = 0;
      for (int r = 0; r < env.world_size; ++r)
        if (r != env.rank && s->add(heartbeat_key(r), 0) == before[r]) os << (n++ ? ", " : "") << r;
      if (n == 0)
        return "every rank is alive: a peer is hung in other work or slower than --dist-timeout " +
               std::to_string(options.timeout_s) + " s";
      return std::string(n == 1 ? "rank " : "ranks ") + os.str() + (n == 1 ? " has" : " have") +
             " stopped (no heartbeat for " + std::to_string(kHeartbeatWindow.count() / 1000.0).substr(0, 3) + " s)";
    } catch (const std::exception&) {
      if (env.agent_store) return "the torchrun agent's store at " + env.master_addr + ":" + std::to_string(env.master_port) + " is gone";
      return "rank 0 has stopped (its rendezvous store at " + env.master_addr + ":" + std::to_string(env.master_port) +
             " is gone)";
    }
  }
};

Distributed& Distributed::instance(const DistOptions& options, const std::string& device) {
  static std::mutex mu;
  static std::unique_ptr<Distributed> self;
  std::lock_guard<std::mutex> lk(mu);
  if (!self) self.reset(new Distributed(read_dist_env(), options, device));
  return *self;
}

Distributed::Distributed(const DistEnv& env, const DistOptions& options, const std::string& device)
    : impl_(std::make_unique<Impl>()) {
  Impl& m = *impl_;
  m.env = env;
  m.options = options;
  SQ_CHECK(options.timeout_s >= 1, "--dist-timeout " << options.timeout_s << ": must be at least 1 second");
  const std::string backend =
      !options.backend.empty() ? options.backend : device.rfind("cuda", 0) == 0 ? "nccl" : "gloo";
  SQ_CHECK(backend == "gloo" || backend == "nccl", "--dist-backend '" << backend << "': allowed: gloo, nccl");
  if (!env.distributed()) return;
  m.backend = backend;
  if (backend == "nccl") m.comm_device = torch::Device(torch::kCUDA, static_cast<int8_t>(env.local_rank));

  const bool serve = env.rank == 0 && !env.agent_store;
  try {
    m.store = connect_store(env, serve, m.timeout());
  } catch (const std::exception& e) {
    SQ_FAIL("data parallel: rank " << env.rank << " of " << env.world_size << " (" << env.launcher
                                   << ") could not " << (serve ? "serve" : "reach")
                                   << " the rendezvous store at " << env.master_addr << ":" << env.master_port
                                   << " within " << options.timeout_s
                                   << " s; check MASTER_ADDR, MASTER_PORT and that every rank was started ("
                                   << e.what() << ")");
  }
  const std::string prefix = env.agent_store ? "/worker/attempt_" + std::to_string(env.restart_count) + "/" : "";
  m.key_prefix = prefix + "sq/";
  auto pg_store = c10::make_intrusive<c10d::PrefixStore>(prefix + "sq/pg", m.store);
  try {
    if (backend == "gloo") {
#ifdef SQ_HAVE_GLOO
      auto o = c10d::ProcessGroupGloo::Options::create(m.timeout());
      // The user's interface, else the address that routes to the master: Gloo's own
      // default (the address the hostname resolves to, else loopback) breaks wherever
      // the hostname maps to another interface, or to none, as inside a namespace.
      if (const char* ifname = std::getenv("GLOO_SOCKET_IFNAME")) {
        m.gloo_address = std::string("interface ") + ifname;
        o->devices.push_back(c10d::ProcessGroupGloo::createDeviceForInterface(ifname));
      } else {
        m.gloo_address = local_address_towards(env.master_addr, env.master_port);
        o->devices.push_back(c10d::ProcessGroupGloo::createDeviceForHostname(m.gloo_address));
      }
      o->threads = 2;
      m.pg = c10::make_intrusive<c10d::ProcessGroupGloo>(pg_store, env.rank, env.world_size, o);
#else
      SQ_FAIL("--dist-backend gloo: spacequant was built without Gloo's headers (install libgloo-dev, "
              "scripts/setup-deps.sh, and rebuild)");
#endif
    } else {
#ifdef USE_C10D_NCCL
      auto o = c10d::ProcessGroupNCCL::Options::create();
      o->timeout = m.timeout();
      m.pg = c10::make_intrusive<c10d::ProcessGroupNCCL>(pg_store, env.rank, env.world_size, o);
#else
      SQ_FAIL("--dist-backend nccl: this libtorch build has no NCCL (USE_C10D_NCCL); use --dist-backend gloo, "
              "or build against a CUDA libtorch");
#endif
    }
  } catch (const Error&) {
    throw;
  } catch (const std::exception& e) {
    SQ_FAIL("data parallel: rank " << env.rank << " could not join the " << backend << " process group of "
                                   << env.world_size << " via " << env.master_addr << ":" << env.master_port
                                   << " (" << e.what() << ")");
  }
  m.heartbeat = std::thread([this] { impl_->beat(); });
  std::fprintf(stderr, "data parallel: rank %d of %d (%s, %s, master %s:%d, this rank at %s)\n", env.rank,
               env.world_size, env.launcher.c_str(), backend.c_str(), env.master_addr.c_str(), env.master_port,
               m.gloo_address.empty() ? "its GPU" : m.gloo_address.c_str());
}

Distributed::~Distributed() {
  Impl& m = *impl_;
  m.stop = true;
  if (m.failed) {
    // A failed group may still hold work stuck on a dead peer: its destructor would wait
    // for it. The process is about to exit with the error; leave it.
    if (m.heartbeat.joinable()) m.heartbeat.detach();
    m.pg.release();
    m.store.release();
    return;
  }
  if (m.heartbeat.joinable()) m.heartbeat.join();
}

const DistEnv& Distributed::env() const { return impl_->env; }
const std::string& Distributed::backend() const { return impl_->backend; }

void Distributed::fail(const std::string& what, const std::string& detail) {
  impl_->failed = true;
  const std::string who = impl_->stopped_ranks();
  SQ_FAIL("data parallel: " << what << " failed on rank " << rank() << " of " << world_size() << ": " << who
                            << " [" << detail << "]");
}

std::shared_ptr<Distributed::Pending> Distributed::all_reduce_async(torch::Tensor t) {
  auto p = std::make_shared<Pending>();
  p->tensor = std::move(t);
  if (!active()) return p;
  SQ_CHECK(p->tensor.is_contiguous(), "all_reduce_async: the tensor must be contiguous");
  std::vector<torch::Tensor> v{p->tensor};
  try {
    p->work = impl_->pg->allreduce(v);
  } catch (const std::exception& e) {
    fail("all-reduce", e.what());
  }
  return p;
}

void Distributed::wait(Pending& p, const char* what) {
  if (!p.work) return;
  try {
    p.work->wait();
  } catch (const std::exception& e) {
    fail(what, e.what());
  }
}

void Distributed::all_reduce_sum(torch::Tensor& t, const char* what) {
  if (!active()) return;
  torch::NoGradGuard g;
  auto flat = t.device() == impl_->comm_device && t.is_contiguous() ? t : t.to(impl_->comm_device).contiguous();
  auto p = all_reduce_async(flat);
  wait(*p, what);
  if (!flat.is_same(t)) t.copy_(flat);
}

std::vector<double> Distributed::all_reduce_sum(std::vector<double> values, const char* what) {
  if (!active() || values.empty()) return values;
  auto t = torch::from_blob(values.data(), {static_cast<int64_t>(values.size())}, torch::kFloat64).clone();
  all_reduce_sum(t, what);
  std::memcpy(values.data(), t.data_ptr<double>(), sizeof(double) * values.size());
  return values;
}

void Distributed::broadcast(const std::vector<torch::Tensor>& tensors, int root, const char* what) {
  if (!active() || tensors.empty()) return;
  torch::NoGradGuard g;
  std::map<c10::ScalarType, std::vector<torch::Tensor>> by_type;
  for (const auto& t : tensors) by_type[t.scalar_type()].push_back(t);
  for (auto& [type, group] : by_type) {
    std::vector<torch::Tensor> flat_parts;
    for (const auto& t : group) flat_parts.push_back(t.detach().reshape(-1));
    std::vector<torch::Tensor> v{torch::cat(flat_parts).to(impl_->comm_device).contiguous()};
    c10d::BroadcastOptions o;
    o.rootRank = root;
    try {
      impl_->pg->broadcast(v, o)->wait();
    } catch (const std::exception& e) {
      fail(what, e.what());
    }
    int64_t offset = 0;
    for (auto& t : group) {
      t.detach().copy_(v[0].narrow(0, offset, t.numel()).view_as(t).to(t.device()));
      offset += t.numel();
    }
  }
}

void Distributed::barrier(const char* what) {
  if (!active()) return;
  // An all-reduce of one value: Gloo's barrier has no timeout of its own here.
  auto t = torch::zeros({1}, torch::kFloat32);
  all_reduce_sum(t, what);
}

namespace {

struct CrossRankSum : public torch::autograd::Function<CrossRankSum> {
  static torch::Tensor forward(torch::autograd::AutogradContext*, torch::Tensor x) {
    auto y = x.detach().contiguous().clone();
    Distributed::instance().all_reduce_sum(y, "sum across ranks (forward)");
    return y;
  }
  static torch::autograd::variable_list backward(torch::autograd::AutogradContext*,
                                                 torch::autograd::variable_list grads) {
    auto g = grads[0].contiguous().clone();
    Distributed::instance().all_reduce_sum(g, "sum across ranks (backward)");
    return {g};
  }
};

}  // namespace

torch::Tensor Distributed::differentiable_sum(const torch::Tensor& x) {
  if (!active()) return x;
  return CrossRankSum::apply(x);
}

// ---------------------------------------------------------------- GradientReducer

struct GradientReducer::Impl {
  struct Slot {
    int bucket = 0;
    int64_t offset = 0;
    bool arrived = false;
  };
  struct Bucket {
    torch::Tensor flat;
    std::vector<int> params;
    int pending = 0;
    std::shared_ptr<Distributed::Pending> work;
  };
  Distributed* dist = nullptr;
  std::vector<torch::Tensor> params;
  std::vector<Slot> slots;
  std::vector<Bucket> buckets;
  std::vector<unsigned> hooks;
  size_t next_launch = 0;
  int64_t bytes = 0, steps = 0;
  double wait_seconds = 0;

  void on_gradient(int i, const torch::Tensor& grad) {
    Slot& s = slots[i];
    Bucket& b = buckets[s.bucket];
    b.flat.narrow(0, s.offset, params[i].numel()).copy_(grad.reshape(-1));
    if (!s.arrived) {
      s.arrived = true;
      --b.pending;
    }
    launch_ready();
  }

  // Buckets go out strictly in index order, so every rank issues the same sequence.
  void launch_ready() {
    while (next_launch < buckets.size() && buckets[next_launch].pending == 0) {
      Bucket& b = buckets[next_launch++];
      b.work = dist->all_reduce_async(b.flat);
    }
  }
};

GradientReducer::GradientReducer(Distributed& dist, std::vector<torch::Tensor> params, int64_t bucket_bytes)
    : impl_(std::make_unique<Impl>()) {
  Impl& m = *impl_;
  m.dist = &dist;
  m.params = std::move(params);
  m.slots.resize(m.params.size());
  if (!dist.active()) return;
  SQ_CHECK(bucket_bytes > 0, "gradient bucket size must be positive");
  int64_t filled = 0;
  for (int i = static_cast<int>(m.params.size()) - 1; i >= 0; --i) {
    const auto& p = m.params[i];
    if (!p.requires_grad()) continue;
    const bool new_bucket = m.buckets.empty() || filled >= bucket_bytes ||
                            m.buckets.back().flat.scalar_type() != p.scalar_type() ||
                            m.buckets.back().flat.device() != p.device();
    if (new_bucket) {
      m.buckets.push_back({torch::empty({0}, p.options()), {}, 0, nullptr});
      filled = 0;
    }
    Impl::Bucket& b = m.buckets.back();
    m.slots[i] = {static_cast<int>(m.buckets.size()) - 1, b.flat.numel(), false};
    b.flat = torch::empty({b.flat.numel() + p.numel()}, p.options().requires_grad(false));
    b.params.push_back(i);
    filled += p.numel() * static_cast<int64_t>(p.element_size());
    m.bytes += p.numel() * static_cast<int64_t>(p.element_size());
  }
  for (auto& b : m.buckets) b.pending = static_cast<int>(b.params.size());
  for (auto& b : m.buckets)
    for (int i : b.params) m.hooks.push_back(m.params[i].register_hook([this, i](torch::Tensor g) {
      impl_->on_gradient(i, g);
    }));
}

GradientReducer::~GradientReducer() {
  Impl& m = *impl_;
  size_t h = 0;
  for (auto& b : m.buckets)
    for (int i : b.params) m.params[i].remove_hook(m.hooks[h++]);
}

void GradientReducer::finish() {
  Impl& m = *impl_;
  if (!m.dist->active()) return;
  torch::NoGradGuard g;
  // A parameter the backward did not reach contributes zero, as with DDP's unused ones.
  for (auto& b : m.buckets)
    for (int i : b.params)
      if (!m.slots[i].arrived) {
        b.flat.narrow(0, m.slots[i].offset, m.params[i].numel()).zero_();
        m.slots[i].arrived = true;
        --b.pending;
      }
  m.launch_ready();
  const auto t0 = Clock::now();
  for (auto& b : m.buckets) m.dist->wait(*b.work, "gradient all-reduce");
  m.wait_seconds += std::chrono::duration<double>(Clock::now() - t0).count();
  const double inv = 1.0 / m.dist->world_size();
  for (auto& b : m.buckets) {
    b.flat.mul_(inv);
    for (int i : b.params) {
      auto& p = m.params[i];
      auto avg = b.flat.narrow(0, m.slots[i].offset, p.numel()).view_as(p);
      if (p.grad().defined())
        p.mutable_grad().copy_(avg);
      else
        p.mutable_grad() = avg.clone();
      m.slots[i].arrived = false;
    }
    b.pending = static_cast<int>(b.params.size());
    b.work.reset();
  }
  m.next_launch = 0;
  ++m.steps;
}

int GradientReducer::buckets() const { return static_cast<int>(impl_->buckets.size()); }
int64_t GradientReducer::bytes_per_step() const { return impl_->bytes; }
double GradientReducer::wait_seconds() const { return impl_->wait_seconds; }
int64_t GradientReducer::steps() const { return impl_->steps; }

}  // namespace sq
