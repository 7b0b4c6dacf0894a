#include "train/initialization.h"

#include <torch/torch.h>

#include "quant/quant_modules.h"
#include "quant/quantized_ursonet.h"
#include "util/error.h"

namespace sq {

int calibrate_quantizers(MobileURSONet& model, DataLoader& loader, int steps, const torch::Device& device,
                         Calibration how) {
  torch::NoGradGuard no_grad;
  // Training mode: the scales must fit what the quantizers see while training (batch
  // statistics), not the running statistics, which lag behind in a short float run and
  // would leave most activations clipped (and batch norm dividing by tiny variances).
  // The running statistics themselves are restored afterwards.
  std::vector<torch::Tensor> saved;
  for (const auto& b : model->buffers(true)) saved.push_back(b.clone());
  model->train();
  start_calibration(*model, how);
  loader.start_epoch(0);
  Batch b;
  for (int i = 0; i < steps && loader.next(b); ++i) model->forward(b.images.to(device));
  const int n = finish_calibration(*model);
  auto buffers = model->buffers(true);
  for (size_t i = 0; i < buffers.size(); ++i) buffers[i].copy_(saved[i]);
  return n;
}

bool copy_weights(MobileURSONet& dst, MobileURSONet& src, const std::string& src_path, QuantizerStates which) {
  torch::NoGradGuard g;
  const bool same_bits = model_bits(*dst).to_json() == model_bits(*src).to_json();
  const bool with_quantizers =
      dst->quantized() && src->quantized() && (which == QuantizerStates::Always || same_bits);
  auto copy = [&](torch::OrderedDict<std::string, torch::Tensor> to,
                  const torch::OrderedDict<std::string, torch::Tensor>& from) {
    for (auto& t : to) {
      if (is_quantizer_state(t.key()) && !with_quantizers) continue;
      const auto* s = from.find(t.key());
      SQ_CHECK(s != nullptr, "--init '" << src_path << "' has no '" << t.key() << "'");
      SQ_CHECK(s->sizes() == t.value().sizes(), "--init '" << src_path << "': '" << t.key() << "' has shape "
                                                           << s->sizes() << ", the model wants " << t.value().sizes());
      t.value().copy_(*s);
    }
  };
  copy(dst->named_parameters(true), src->named_parameters(true));
  copy(dst->named_buffers(true), src->named_buffers(true));
  return with_quantizers;
}

}  // namespace sq
