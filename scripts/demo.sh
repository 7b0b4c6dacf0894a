#!/usr/bin/env bash
# The main job on a small synthetic dataset, end to end: install, build, render a
# SPEED-layout dataset, train a Float32 Mobile-URSONet, evaluate it against the
# constant predictor, write a Kelvins submission, then fine-tune it with the paper's
# mixed-precision bit widths (QAT) and evaluate that with the fake-quant and the
# integer-exact engine, export it (QONNX, integer graph, HLS C++ folded for 250 FPS)
# and C-simulate the HLS C++ against the integer engine. About 15 minutes on 2 cores.
# Knobs (environment): OUT (default demo-out), COUNT, EPOCHS, QAT_EPOCHS, IMAGE_SIZE, THREADS.
set -euo pipefail
cd "$(dirname "$0")/.."
OUT=${OUT:-demo-out}
COUNT=${COUNT:-2000}
EPOCHS=${EPOCHS:-12}
QAT_EPOCHS=${QAT_EPOCHS:-4}
IMAGE_SIZE=${IMAGE_SIZE:-96x96}
BATCH=${BATCH:-16}
THREADS=${THREADS:-0}

scripts/setup-deps.sh
scripts/build.sh --target spacequant_cli
SQ=${BUILD_DIR:-build}/spacequant

mkdir -p "$OUT"
start=$(date +%s)
echo "== 1/8 render $COUNT training + $((COUNT / 10)) test images (approach scenario: 4-12 m, attitude within 60 deg)"
"$SQ" synth --out "$OUT/data" --count "$COUNT" --test-count $((COUNT / 10)) --size 480x300 \
  --distance 4,12 --orientation-spread 60 --seed 7 --force
echo "== 2/8 train Float32 Mobile-URSONet: $EPOCHS epochs at $IMAGE_SIZE"
"$SQ" train --data "$OUT/data" --out "$OUT/run" --epochs "$EPOCHS" --batch "$BATCH" --image-size "$IMAGE_SIZE" \
  --ori-bins 8 --milestones 0.6,0.85 --threads "$THREADS" --force
echo "== 3/8 evaluate best.pt on the validation split, next to the constant predictor"
"$SQ" eval --data "$OUT/data" --checkpoint "$OUT/run/best.pt" --baseline --json "$OUT/eval.json" --threads "$THREADS"
echo "== 4/8 Kelvins submission for the test split, and its score"
"$SQ" predict --data "$OUT/data" --checkpoint "$OUT/run/best.pt" --split test --out "$OUT/submission.csv" \
  --threads "$THREADS" >/dev/null
"$SQ" score --pred "$OUT/submission.csv" --labels "$OUT/data/test.json" --json "$OUT/test_score.json"
echo "== 5/8 QAT with the paper's bit widths (weights 4/6/4 then 3, activations 4) from best.pt: $QAT_EPOCHS epochs"
"$SQ" train --data "$OUT/data" --out "$OUT/run-paper" --bits paper --init "$OUT/run/best.pt" --epochs "$QAT_EPOCHS" \
  --milestones 0.75 --lr 0.001 --batch "$BATCH" --image-size "$IMAGE_SIZE" --ori-bins 8 --threads "$THREADS" --force
echo "== 6/8 evaluate the quantized best.pt: fake quant (torch) and integer-exact (int) engines"
for engine in torch int; do
  "$SQ" eval --data "$OUT/data" --checkpoint "$OUT/run-paper/best.pt" --engine $engine \
    --json "$OUT/eval_paper_$engine.json" --threads "$THREADS" >/dev/null
  echo "  $engine: $(cat "$OUT/eval_paper_$engine.json" | tr -d '\n ')"
done
echo "== 7/8 export the quantized model: QONNX, the integer dataflow graph, the HLS C++ folded for 250 FPS"
"$SQ" export --checkpoint "$OUT/run-paper/best.pt" --out "$OUT/export" --format qonnx,int,hls --force \
  | grep -E "^target|^estimated on|^FIFOs|^wrote"
echo "== 8/8 C simulation of the HLS C++ (g++) against the integer engine, bit for bit"
"$SQ" csim --export "$OUT/export" --data "$OUT/data" --count 2 --json "$OUT/csim.json" | tail -3
echo
echo "demo finished in $(( $(date +%s) - start )) s. Results:"
echo "  $OUT/run/metrics.csv     per-epoch loss and validation metrics"
echo "  $OUT/run/best.pt         best checkpoint (by validation ESA)"
echo "  $OUT/eval.json           validation metrics vs the constant predictor"
echo "  $OUT/submission.csv      Kelvins submission for the test split ($OUT/test_score.json)"
echo "  $OUT/run-paper/best.pt   mixed-precision (paper) QAT checkpoint"
echo "  $OUT/eval_paper_*.json   its validation metrics, fake-quant and integer engines"
echo "  $OUT/export/             model.onnx (QONNX), int/graph.json + .npy (integer graph), export.json"
echo "  $OUT/export/hls/         HLS C++ (top.cpp, params/, sq_hls/), folding.json / folding.md (folding, resources, FIFOs)"
echo "  $OUT/csim.json           C simulation vs the integer engine: bit_exact, clocks per unit"
