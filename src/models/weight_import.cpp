#include "models/weight_import.h"

#include <torch/torch.h>

#include <cmath>

#include "util/error.h"

namespace sq {

namespace {

bool starts_with(const std::string& s, const std::string& prefix) {
  return s.compare(0, prefix.size(), prefix) == 0;
}

bool is_head_key(const std::string& k) { return starts_with(k, "pos.") || starts_with(k, "ori."); }

}  // namespace

int ori_bins_in_state_dict(const StateDict& sd, const std::string& source) {
  auto it = sd.find("ori.1.weight");
  if (it == sd.end()) return 0;
  SQ_CHECK(it->second.dim() == 2, "'" << source << "': 'ori.1.weight' has shape " << it->second.sizes()
                                      << ", expected [N^3, channels]");
  const int64_t rows = it->second.size(0);
  const int64_t n = std::llround(std::cbrt(static_cast<double>(rows)));
  SQ_CHECK(n * n * n == rows, "'" << source << "': 'ori.1.weight' has " << rows
                                  << " rows, which is not N^3 for any number of orientation bins N");
  return static_cast<int>(n);
}

ImportReport import_state_dict(MobileURSONet& model, const StateDict& sd, bool partial,
                               const std::string& source) {
  ImportReport r;
  StateDict kept;
  for (const auto& kv : sd) {
    if (starts_with(kv.first, "classifier.")) {
      r.ignored.push_back(kv.first);
      continue;
    }
    r.heads_from_file = r.heads_from_file || is_head_key(kv.first);
    kept.insert(kv);
  }

  // A width mismatch shows first at the first conv: say which option fixes it.
  auto first = kept.find("features.0.0.weight");
  const auto& layer0 = model->table().at(0);
  if (first != kept.end() && first->second.dim() == 4 && first->second.size(0) != layer0.cout) {
    SQ_FAIL("'" << source << "': 'features.0.0.weight' has shape " << first->second.sizes()
                << " but the model at width_mult " << model->config().width_mult << " expects ["
                << layer0.cout << ", 3, 3, 3]; pass the file's --width-mult");
  }

  // Mis-shaped keys throw here; missing and unexpected ones are judged below.
  r.load = load_state_dict(*model, kept, /*partial=*/true, source);
  if (!r.heads_from_file) {
    std::vector<std::string> missing;
    for (const auto& k : r.load.missing)
      if (!is_head_key(k)) missing.push_back(k);
    r.load.missing.swap(missing);
  }
  if (!partial) require_complete(r.load, source);
  return r;
}

}  // namespace sq
