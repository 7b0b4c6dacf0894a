// Sweep results (docs/sensitivity.md): one JSON line per finished run in DIR/results.jsonl.
// Appends take an exclusive lock and write the whole line in one write() + fsync, so
// concurrent shards never interleave and a killed process loses at most its own
// unfinished line, which readers skip.
#pragma once

#include <cstdint>
#include <map>
#include <nlohmann/json_fwd.hpp>
#include <string>
#include <vector>

namespace sq {

// What a sweep run changes in its one layer: "weight:B" (B = 1 binarized) or "act:B".
struct Probe {
  enum class Kind { Weight, Act } kind = Kind::Weight;
  int bits = 1;
  std::string str() const;
  static Probe parse(const std::string& text);  // errors name the value and the forms
};

// How a row measured its layer's sensitivity (sensitivity/methods.h):
//   qat      the paper's: probe the layer, QAT fine-tune, ESA on the validation split;
//   ptq      probe the layer of the int8 model, re-estimate batch norm, evaluate (no training);
//   ptq-raw  the same without the re-estimation: the probe's raw effect (batch norm as
//            trained), what a Hessian's Taylor expansion describes;
//   hessian  HAWQ-V2 as published: Hutchinson trace of the Float32 loss Hessian of the
//            layer's weights times the weights' quantization error ||Q_b(W) - W||^2, a
//            predicted loss increase per bit width;
//   hessian-int8  the same on the int8 QAT model (its fake quantizers on), with the error
//            left after the per-channel rescale that batch norm absorbs.
enum class SweepMethod { Qat, Ptq, PtqRaw, Hessian, HessianInt8 };
const char* sweep_method_name(SweepMethod m);
SweepMethod parse_sweep_method(const std::string& text);  // errors name the value and the methods
const std::vector<SweepMethod>& all_sweep_methods();      // qat, ptq, ptq-raw, hessian, hessian-int8
// hessian and hessian-int8 predict a loss increase per bit width; qat and the ptq methods measure ESA.
bool predicts_loss(SweepMethod m);
bool predicts_loss(const std::string& method_name);

struct SweepRow {
  int layer = -1;  // -1: the baseline run of the base config
  std::string name = "baseline", role = "baseline";
  int64_t params = 0, macs = 0;
  std::string probe = "none";  // "weight:1"...; "none" for the baseline
  std::string base = "int8";   // the base bit-width config
  std::string method = "qat";  // qat, ptq, hessian
  // The seed of the run: baselines 0, 1, ... (their spread is the noise); layer runs 0,
  // and 1, 2, ... for the repeats of a test-retest (sensitivity run --repeat).
  int repeat = 0;
  double esa_score = 0, e_q_deg = 0, e_t_m = 0;
  double val_loss = 0;         // ptq, hessian: validation loss (0 when not measured)
  // hessian: the predicted loss increase at every weight bit width (1..8) and its
  // standard error at the probe's bits; empty for qat and ptq, whose delta is measured.
  std::map<int, double> predicted_delta;
  double delta_std = 0;
  int epochs = 0;
  double seconds = 0;
  int merged_repeats = 1;  // not stored: the layer rows averaged into this one (mean_over_repeats)

  bool is_baseline() const { return layer < 0; }
  std::string key() const;  // identity of the run: layer, probe, base, method, repeat
};

nlohmann::json sweep_row_to_json(const SweepRow& r);
SweepRow sweep_row_from_json(const nlohmann::json& j, const std::string& where);

// DIR/results.jsonl, or the file itself when `path` ends in .jsonl or .csv.
std::string results_path(const std::string& dir_or_file);
// Every complete row, first occurrence of each key, in file order. A line that does
// not parse (a run killed while writing) is skipped with a warning on stderr. A .csv
// (what `sensitivity merge` writes) is read by its header; a bad cell is an error.
std::vector<SweepRow> read_sweep_results(const std::string& dir_or_file);
void append_sweep_result(const std::string& dir, const SweepRow& row);

// DIR/diverged.jsonl: the runs that diverged after their retries (train/divergence.h),
// one per line {"row": the row's identity, "diverged": {"epoch", "tensor", "retries",
// "message"}}. Not rows of results.jsonl: nothing was measured. A rerun of the sweep
// skips them like finished runs.
struct DivergedRun {
  SweepRow row;
  int epoch = 0, retries = 0;
  std::string tensor, message;
  std::string text() const;  // "layer 3 (features.3.conv.0.0) weight:1 diverged at epoch 1 (...) after 2 retries"
};
void append_diverged_run(const std::string& dir, const DivergedRun& run);
std::vector<DivergedRun> read_diverged_runs(const std::string& dir);

// results.csv: layer,name,role,params,macs,probe,base,method,repeat,esa_score,e_q_deg,
// e_t_m,val_loss,predicted_delta,delta_std,epochs,seconds (predicted_delta: "1=...;2=...").
void write_sweep_csv(const std::string& path, const std::vector<SweepRow>& rows);

}  // namespace sq
