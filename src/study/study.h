// `spacequant study`: the paper's co-design pipeline on one dataset, stage by stage,
// each stage's outputs in its own subdirectory of DIR:
//   float        Float32 training                                  DIR/float/
//   int8         Int8 QAT from float/best.pt                       DIR/int8/
//   sensitivity  one layer binarized at a time, the rest int8, by
//                three methods: qat (the paper's, on sweep_layers),
//                ptq and hessian (every layer), baselines twice    DIR/sensitivity/
//   allocate     weight bits per layer from allocation_method's
//                sensitivities within the paper config's weight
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
  std::string allocation_method = "hessian";  // whose sensitivities the allocation uses
  std::vector<int> candidates{3, 4, 6, 8};  // allocation's weight bit widths
  double target_fps = 250, clock_mhz = 187.5;
  std::string board = "zcu104";
  uint64_t seed = 1001;
  int threads = 0, workers = -1;  // 0 / -1: from the process's CPUs (util/cpus.h)
  std::string device = "cpu";
  bool resume = false, force = false;

  // "quick": 96x96, 8 + 3 epochs, a qat sweep of 13 layers (every role) of 1 epoch
  // (about 30 minutes on 2 cores for 2,000 images); "full": the paper's protocol
  // (240x240, 20-epoch QAT, all 52 layers). Errors name the value and what is allowed.
  static StudyConfig for_scale(const std::string& scale);
};
nlohmann::json study_config_to_json(const StudyConfig& c);
StudyConfig study_config_from_json(const nlohmann::json& j, const std::string& where);
// study.json as --resume reads it: {"format", "config": {...}, "stages": {stage: {"seconds"}}},
// checked (errors name the file and key); its "config" goes to study_config_from_json.
nlohmann::json read_study_state(const std::string& path);

// The stage names, in order.
const std::vector<std::string>& study_stages();

struct StudyResult {
  std::vector<std::string> ran, skipped;  // stage names
  std::string report;                     // DIR/report.md
};

StudyResult run_study(const StudyConfig& c);

}  // namespace sq
