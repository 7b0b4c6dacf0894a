#include "export/engine/int_graph_runner.h"

#include <ATen/Parallel.h>
#include <torch/torch.h>

#include "export/ir/from_model.h"
#include "export/ir/passes.h"
#include "util/error.h"

namespace sq {

Engine parse_engine(const std::string& name) {
  if (name == "torch") return Engine::Torch;
  if (name == "int") return Engine::Integer;
  SQ_FAIL("--engine '" << name << "' is not an engine; allowed: torch (the model in libtorch: Float32, or the exact "
                          "quantized evaluation), int (the export's integer graph)");
}

IntegerPath parse_integer_path(const std::string& name) {
  if (name == "fast") return IntegerPath::Fast;
  if (name == "reference") return IntegerPath::Reference;
  SQ_FAIL("integer engine path '" << name << "': allowed: fast, reference");
}


IntGraphRunner::IntGraphRunner(MobileURSONetImpl& model, IntegerPath path)
    : IntGraphRunner(streamline(build_export_graph(model)), path) {}

IntGraphRunner::IntGraphRunner(ExportGraph streamlined, IntegerPath path)
    : engine_(std::move(streamlined)), path_(path) {
  if (path_ == IntegerPath::Fast) fast_ = std::make_unique<FastIntGraphEngine>(engine_.graph());
}

QuantTensor IntGraphRunner::codes(const torch::Tensor& images, CodeTrace* trace) const {
  const Value& in = engine_.graph().value(engine_.graph().input);
  SQ_CHECK(images.dim() == 4 && images.size(1) == in.shape[0] && images.size(2) == in.shape[1] &&
               images.size(3) == in.shape[2],
           "integer engine: images " << images.sizes() << " do not match the graph input [B, " << in.shape[0] << ", "
                                     << in.shape[1] << ", " << in.shape[2] << "]");
  const Value& out = engine_.output();
  if (fast_) return {fast_->run(images, trace).to(torch::kFloat64), out.scale};
  SQ_CHECK(trace == nullptr, "integer engine: the reference path keeps no trace");
  const auto x = images.to(torch::kCPU, torch::kFloat32).contiguous();
  const int64_t batch = x.size(0), per_image = x[0].numel();
  const int64_t out_numel = out.shape[0] * out.shape[1] * out.shape[2];
  auto y = torch::empty({batch, out.shape[0], out.shape[1], out.shape[2]}, torch::kInt32);
  at::parallel_for(0, batch, 1, [&](int64_t begin, int64_t end) {
    for (int64_t i = begin; i < end; ++i) {
      const auto codes = engine_.run(x.data_ptr<float>() + i * per_image);
      std::copy(codes.begin(), codes.end(), y.data_ptr<int32_t>() + i * out_numel);
    }
  });
  return {y.to(torch::kFloat64), out.scale};
}

torch::Tensor IntGraphRunner::features(const torch::Tensor& images) const {
  return features_from_codes(codes(images), images.device());
}

}  // namespace sq
