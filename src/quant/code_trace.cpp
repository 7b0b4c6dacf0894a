#include "quant/code_trace.h"

#include <torch/torch.h>

#include "util/error.h"

namespace sq {

namespace {
thread_local ActQuantRecorder* g_recorder = nullptr;
}

void accumulate_differences(const CodeTrace& a, const CodeTrace& b, std::vector<CodeDifference>& into) {
  std::map<std::string, const torch::Tensor*> in_b;
  for (const auto& v : b) in_b[v.name] = &v.codes;
  for (const auto& v : a) {
    const auto it = in_b.find(v.name);
    if (it == in_b.end()) continue;
    SQ_CHECK(v.codes.sizes() == it->second->sizes(),
             "codes of '" << v.name << "': shapes " << v.codes.sizes() << " and " << it->second->sizes());
    CodeDifference* d = nullptr;
    for (auto& e : into)
      if (e.name == v.name) d = &e;
    if (!d) {
      into.push_back({v.name, 0, 0});
      d = &into.back();
    }
    d->codes += v.codes.numel();
    d->differ += v.codes.to(torch::kFloat64).ne(it->second->to(torch::kFloat64)).sum().item<int64_t>();
  }
}

const CodeDifference* first_difference(const std::vector<CodeDifference>& d) {
  for (const auto& e : d)
    if (e.differ > 0) return &e;
  return nullptr;
}

int64_t total_differing(const std::vector<CodeDifference>& d) {
  int64_t n = 0;
  for (const auto& e : d) n += e.differ;
  return n;
}

ActQuantRecorder::ActQuantRecorder(std::map<const ActQuantizerImpl*, std::string> names)
    : names_(std::move(names)), previous_(g_recorder) {
  g_recorder = this;
}

ActQuantRecorder::~ActQuantRecorder() { g_recorder = previous_; }

ActQuantRecorder* ActQuantRecorder::current() { return g_recorder; }

void ActQuantRecorder::record(const ActQuantizerImpl& q, const torch::Tensor& values, double scale) {
  const auto it = names_.find(&q);
  if (it == names_.end()) return;
  const int use = uses_[&q]++;
  torch::NoGradGuard no_grad;
  trace_.push_back({use == 0 ? it->second : it->second + ".proj",
                    torch::round(values.detach().to(torch::kCPU, torch::kFloat64) / scale)});
}

CodeTrace ActQuantRecorder::take() {
  uses_.clear();
  return std::move(trace_);
}

}  // namespace sq
