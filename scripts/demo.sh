#!/usr/bin/env bash
# The main job on a small synthetic dataset, end to end: install, build, render a
# SPEED-layout dataset, then `spacequant study --scale quick`: the paper's pipeline
# (Float32 training, Int8 QAT, the layer sensitivity sweep by three methods (qat, ptq,
# hessian), bit allocation against the paper map, mixed-precision QAT of both maps with
# two seeds each, evaluation (the exact quantized forward, the integer engine, quantizer
# health), export to QONNX, the integer graph, HLS C++ and Verilog folded for 250 FPS, C
# simulation of that C++ on every validation image, cycle-level simulation of the Verilog
# (Verilator) on 8 of them, and compare-maps: the allocation against the paper map and, at
# 70% of its weight memory, against uniform, random and reversed maps of equal cost, 3
# paired seeds each) into report.md; then a Kelvins submission of
# the mixed-precision model through the integer engine, scored; last, single-event-upset
# campaigns on the allocated design (per-layer vulnerability, ECC and TMR of its most
# vulnerable units). About 47 minutes on 2 cores (after the build; 19 of them the comparison).
# Knobs (environment): OUT (default demo-out), COUNT, SCALE (quick), THREADS, SEU_TRIALS (20 per fault space).
set -euo pipefail
cd "$(dirname "$0")/.."
OUT=${OUT:-demo-out}
COUNT=${COUNT:-2000}
SCALE=${SCALE:-quick}
THREADS=${THREADS:-0}

scripts/setup-deps.sh
scripts/build.sh --target spacequant_cli
SQ=${BUILD_DIR:-build}/spacequant

mkdir -p "$OUT"
start=$(date +%s)
echo "== 1/4 render $COUNT training + $((COUNT / 10)) test images (approach scenario: 4-12 m, attitude within 60 deg)"
"$SQ" render --out "$OUT/data" --count "$COUNT" --test-count $((COUNT / 10)) --size 480x300 \
  --distance 4,12 --orientation-spread 60 --seed 7 --force
echo "== 2/4 the study (--scale $SCALE): float, int8, sensitivity, allocate, paper, allocated (2 seeds each), eval, export, csim, rtlsim, compare"
"$SQ" study --data "$OUT/data" --out "$OUT/study" --scale "$SCALE" --ori-bins 8 --threads "$THREADS" --force
echo "== 3/4 Kelvins submission of the allocated mixed-precision model (integer engine) for the test split"
"$SQ" predict --data "$OUT/data" --checkpoint "$OUT/study/allocated/best.pt" --engine int --split test \
  --out "$OUT/submission.csv" --threads "$THREADS" >/dev/null
"$SQ" score --pred "$OUT/submission.csv" --labels "$OUT/data/test.json" --json "$OUT/test_score.json"
echo "== 4/4 single-event upsets in the allocated design: every layer's weights, thresholds and streams; ECC and TMR of the 3 most vulnerable"
"$SQ" seu --export allocated="$OUT/study/export" --data "$OUT/data" --out "$OUT/seu" --trials "${SEU_TRIALS:-20}" \
  --images 100 --protect top:3 --threads "$THREADS" --force
echo
sed -n '/^## Table I/,/^## Layer sensitivity/p' "$OUT/study/report.md" | sed '$d'
sed -n '/^## Allocation against/,/^Quantizer health/p' "$OUT/study/report.md" | sed '$d'
sed -n '/^## Does the allocation beat/,/^## Stage times/p' "$OUT/study/report.md" | sed '$d'
echo "demo finished in $(( $(date +%s) - start )) s. Results:"
echo "  $OUT/study/report.md        Table I analogue, sensitivity figures, bit-width map, folding, stage times"
echo "  $OUT/study/{float,int8,paper,allocated}/   training runs (metrics.csv, best.pt)"
echo "  $OUT/study/sensitivity/     the layer sweep (qat, ptq, hessian): results.csv, report.md, PNG figures per method"
echo "  $OUT/study/allocated.json   the allocated bit-width config (allocated_bit_width.json: FPGA-SpacePose form)"
echo "  $OUT/study/eval.json        validation metrics of every model and engine"
echo "  $OUT/study/export/          model.onnx (QONNX), int/ (integer graph), hls/ (HLS C++, folding.json, folding.md), rtl/ (Verilog)"
echo "  $OUT/study/csim.json        C simulation of the HLS C++ vs the integer engine: bit_exact, poses, clocks"
echo "  $OUT/study/rtlsim.json      Verilator simulation of the Verilog: bit_exact, measured vs estimated FPS, FIFO occupancy"
echo "  $OUT/study/compare/         the allocation against the paper map and maps of equal cost: b1/, b0.7/ (report.md), pareto_kbits.png"
echo "  $OUT/submission.csv         Kelvins submission for the test split ($OUT/test_score.json)"
echo "  $OUT/seu/                   upset campaigns: report.md, vulnerability_allocated.png, seu.json, trials.csv"
