#include "export/engine/engine_agreement.h"

#include <torch/torch.h>

#include <nlohmann/json.hpp>
#include <sstream>

#include "export/engine/int_graph_runner.h"
#include "quant/exact_evaluator.h"

namespace sq {

namespace {

void compare(const CodeTrace& exact, const QuantTensor& exact_out, const CodeTrace& other, const QuantTensor& other_out,
             EvaluationComparison& into) {
  accumulate_differences(other, exact, into.values);
  const auto differ = other_out.codes.ne(exact_out.codes).reshape({exact_out.codes.size(0), -1}).any(1);
  into.images_differing += differ.sum().item<int64_t>();
}

nlohmann::json comparison_json(const EvaluationComparison& c) {
  nlohmann::json layers = nlohmann::json::array();
  int64_t codes = 0;
  for (const auto& d : c.values) {
    codes += d.codes;
    layers.push_back({{"name", d.name}, {"codes", d.codes}, {"differ", d.differ}});
  }
  const CodeDifference* first = first_difference(c.values);
  return {{"codes", codes},
          {"differ", total_differing(c.values)},
          {"images_differing", c.images_differing},
          {"first_differing_value", first ? nlohmann::json(first->name) : nlohmann::json(nullptr)},
          {"values", layers}};
}

}  // namespace

EngineAgreement measure_agreement(MobileURSONetImpl& model, DataLoader& loader) {
  torch::NoGradGuard no_grad;
  model.eval();
  const ExactEvaluator exact(model);
  const IntGraphRunner integer(model);
  EngineAgreement a;
  loader.start_epoch(0);
  Batch b;
  while (loader.next(b)) {
    const auto images = b.images.to(torch::kCPU);
    CodeTrace te, ti, tf;
    const QuantTensor e = exact.codes(images, &te);
    const QuantTensor i = integer.codes(images, &ti);
    const QuantTensor f = fake_quant_codes(model, images, &tf);
    compare(te, e, ti, i, a.integer);
    compare(te, e, tf, f, a.fake_quant);
    a.images += images.size(0);
  }
  return a;
}

nlohmann::json agreement_to_json(const EngineAgreement& a) {
  return {{"images", a.images},
          {"integer_vs_exact", comparison_json(a.integer)},
          {"fake_quant_vs_exact", comparison_json(a.fake_quant)}};
}

std::string describe_comparison(const nlohmann::json& c, const std::string& what) {
  std::ostringstream out;
  const int64_t differ = c.at("differ"), codes = c.at("codes");
  if (differ == 0) {
    out << what << " equals the exact evaluation on all " << codes << " codes of every quantized value";
    return out.str();
  }
  out << what << " differs from the exact evaluation on " << differ << " of " << codes << " codes ("
      << c.at("images_differing").get<int64_t>() << " images' backbone outputs differ); first at '"
      << c.at("first_differing_value").get<std::string>() << "'";
  for (const auto& v : c.at("values"))
    if (v.at("name") == c.at("first_differing_value")) out << " (" << v.at("differ").get<int64_t>() << " of " << v.at("codes").get<int64_t>() << " codes)";
  return out.str();
}

}  // namespace sq
