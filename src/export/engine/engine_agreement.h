// How a quantized model's evaluations agree, value by value over a dataset:
//   exact      its one definition (quant/exact_evaluator.h), what eval reports;
//   integer    the export's streamlined integer graph (export/engine/int_graph_runner.h): must
//              equal exact on every code of every value;
//   fake-quant training's float32 forward: measured, allowed to differ (a value within
//              float32 rounding of a code boundary can land on its other side).
// Values are named as the export graph names them (quant/code_trace.h), so a difference
// names its layer.
#pragma once

#include <nlohmann/json_fwd.hpp>
#include <string>
#include <vector>

#include "data/loader.h"
#include "models/ursonet.h"
#include "quant/code_trace.h"

namespace sq {

struct EvaluationComparison {
  std::vector<CodeDifference> values;  // per quantized value, network order
  int64_t images_differing = 0;        // images whose backbone output codes differ
};

struct EngineAgreement {
  int64_t images = 0;
  EvaluationComparison integer;     // integer graph vs exact
  EvaluationComparison fake_quant;  // fake-quant forward vs exact
};

// Runs the three evaluations on every batch of `loader` (images only; CPU).
EngineAgreement measure_agreement(MobileURSONetImpl& model, DataLoader& loader);

nlohmann::json agreement_to_json(const EngineAgreement& a);
// One sentence per comparison: equal on every code, or the first layer that differs and
// how many codes and images.
std::string describe_comparison(const nlohmann::json& comparison, const std::string& what);

}  // namespace sq
