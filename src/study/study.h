// `spacequant study`: the paper's co-design pipeline on one dataset, stage by stage,
// each stage's outputs in its own subdirectory of DIR:
//   float        Float32 training                                  DIR/float/
//   int8         Int8 QAT from float/best.pt                       DIR/int8/
//   sensitivity  one layer binarized at a time, the rest int8, by
//                three methods: qat (the paper's, on sweep_layers),
//                ptq and hessian (every layer), baselines twice    DIR/sensitivity/
//   allocate     weight bits per layer from allocation_method's
//                sensitivities (auto: the method the sweep's own
//                measurements rank best, sensitivity/method_choice.h;
//                allocation.json says which and why) within the paper config's weight
//                memory; the paper map kept unless the predicted
//                gain exceeds its uncertainty                      DIR/allocated.json, allocation.json
//   paper        QAT with the paper's bit widths                   DIR/paper/
//   allocated    QAT with the allocated bit widths                 DIR/allocated/
//   paper_seed2, allocated_seed2: the same with the next seed      DIR/paper_seed2/, allocated_seed2/
//   allocated_fpga(_seed2): QAT of the map allocated within the
//                paper map's LUT and BRAM18 at the target rate     DIR/allocated_fpga/, allocated_fpga.json
//   eval         every model on the validation split, the allocated
//                one through the integer engine too, and every
//                quantized model's quantizer health                DIR/eval.json
//   export       QONNX, integer graph, HLS C++ folded for the fps  DIR/export/
//   csim         the HLS C++ on every validation image, its poses  DIR/csim.json
//   rtlsim       the same design as Verilog, cycle by cycle
//                (Verilator), on the first rtlsim_images
//                validation images: codes against the integer
//                engine, measured vs estimated FPS, FIFO occupancy DIR/rtlsim.json
//   compare      does the allocation beat maps of equal cost? For
//                each of compare_budgets (fractions of the paper
//                map's weight memory) compare-maps with paired
//                seeds, scored on the labelled test split (or a
//                holdout): at the paper budget the study's allocated
//                map against the paper map, below it the allocation
//                against uniform, compare_random random and the
//                reversed maps of the same cost; Pareto figures    DIR/compare/
//   codesign     the frame rate / accuracy frontier on the board
//                (codesign/codesign.h) for codesign_rates at the
//                deployment size, with compare's seeds and epochs;
//                the fastest design at the paper map's accuracy
//                exported, simulated and synthesized (none: no
//                rates, the quick scale's default)                  DIR/codesign/
// then DIR/report.md (report.h) from what the stages wrote. DIR/study.json records the
// config and each finished stage with its time; --resume skips finished stages and
// continues a stage a kill interrupted (training resumes from last.pt, the sweep
// keeps its recorded runs).
#pragma once

#include <nlohmann/json_fwd.hpp>
#include <string>
#include <vector>

#include "models/model_config.h"

namespace sq {

struct StudyConfig {
  std::string data, out;
  std::string scale = "quick";
  ModelConfig model;  // image size, width, orientation bins
  int batch = 16;
  int float_epochs = 8;
  double float_lr = 0.01;
  int qat_epochs = 3;
  double qat_lr = 0.001;
  int sweep_epochs = 1;
  std::string sweep_layers = "roles";  // the qat sweep's layers ("" = all 52; "roles": every role)
  int ptq_images = 256;               // ptq: batch-norm re-estimation images
  int hessian_samples = 64;           // hessian: Hutchinson samples
  int rtlsim_images = 8;              // rtlsim: validation frames through the Verilog (0: no rtlsim stage)
  std::string allocation_method = "auto";  // whose sensitivities the allocation uses (auto: by the sweep's evidence)
  std::vector<int> candidates{3, 4, 6, 8};  // allocation's weight bit widths
  // The compare stage (empty budgets: no such stage).
  std::vector<double> compare_budgets{1.0, 0.7};      // fractions of the paper map's weight memory
  std::vector<int> compare_candidates{2, 3, 4, 6, 8};  // below the paper budget a 3-bit floor does not fit
  int compare_seeds = 3;                              // paired seeds per map
  int compare_random = 3;                             // random maps of equal cost per budget below 1
  int compare_epochs = 2;                             // QAT epochs of each comparison run
  bool compare_controls_at_paper_budget = false;      // also uniform / random / reversed at 1.0
  // The codesign stage (empty rates: no such stage): the designs at deploy_h x deploy_w.
  std::vector<double> codesign_rates;
  int deploy_h = 240, deploy_w = 240;
  bool codesign_synthesis = true;  // synth-rtl of the chosen design (Yosys; tens of minutes at 240x240)
  double target_fps = 250, clock_mhz = 187.5;
  std::string board = "zcu104";
  uint64_t seed = 1001;
  int threads = 0, workers = -1;  // 0 / -1: from the process's CPUs (util/cpus.h)
  std::string device = "cpu";
  bool resume = false, force = false;
  // Every training run's restarts after a divergence (train/divergence.h); a sweep or
  // comparison run that still diverges is recorded as diverged. Not saved in study.json.
  int retries = 2;
  double retry_lr_factor = 0.3;

  // "quick": 96x96, 8 + 3 epochs, a qat sweep of 13 layers (every role) of 1 epoch,
  // the comparison at budgets 1.0 and 0.7 with 3 seeds of 2-epoch QAT and 3 random
  // maps; "full": the paper's protocol (240x240, 20-epoch QAT, all 52 layers), the
  // comparison at 1.0, 0.7 and 0.5 with 8 seeds, 5 random maps and every control at every
  // budget, the codesign stage at 250, 375, 500, 750 and 1000 FPS. Errors name the value
  // and what is allowed.
  static StudyConfig for_scale(const std::string& scale);
};
nlohmann::json study_config_to_json(const StudyConfig& c);
StudyConfig study_config_from_json(const nlohmann::json& j, const std::string& where);
// study.json as --resume reads it: {"format", "config": {...}, "stages": {stage: {"seconds"}}},
// checked (errors name the file and key); its "config" goes to study_config_from_json.
nlohmann::json read_study_state(const std::string& path);

// The compare stage's directory name of a budget fraction: "b1", "b0.7" (DIR/compare/b0.7/).
std::string compare_budget_tag(double fraction);

// The stage names, in order.
const std::vector<std::string>& study_stages();

struct StudyResult {
  std::vector<std::string> ran, skipped;  // stage names
  std::string report;                     // DIR/report.md
};

StudyResult run_study(const StudyConfig& c);

}  // namespace sq
