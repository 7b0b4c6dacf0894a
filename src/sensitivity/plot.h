// Figures and report of a sweep (the paper's Figure 3), drawn with OpenCV:
//   DIR/esa_vs_index.png, DIR/esa_vs_params.png (log x), DIR/esa_vs_macs.png (log x):
//   one point per layer run (one colour per probe), the first baseline as a dashed line
//   and the spread of the baselines (seeds) as a band; the legend above the plot box and
//   a left margin as wide as the y tick labels need;
//   DIR/report.md: each method's layers ranked by how much the probe costs, the methods'
//   test-retest reliability and agreement (Spearman over all layers and over the top k),
//   and the Hessian methods' per-bit predictions against measured ptq drops.
#pragma once

#include <string>
#include <vector>

#include "sensitivity/ranking.h"
#include "sensitivity/results.h"

namespace sq {

constexpr int kPlotWidth = 960, kPlotHeight = 600;

// Writes the three PNGs and returns their paths.
std::vector<std::string> plot_sweep(const std::string& dir, const std::vector<SweepRow>& rows);
// `diverged`: the sweep's diverged runs (read_diverged_runs), named in their own section.
void write_sweep_report(const std::string& path, const std::vector<SweepRow>& rows, int top_k = kDefaultTopK,
                        const std::vector<DivergedRun>& diverged = {});

}  // namespace sq
