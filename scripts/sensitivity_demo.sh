#!/usr/bin/env bash
# The paper's study on a small synthetic set, end to end: a Float32 model, the 52-layer
# sensitivity sweep (each layer binarized in an int8 network, QAT fine-tuned), its
# figures and ranking, bit-width allocation (the paper's rule and a memory budget), and
# QAT of the allocated configs. About 20 minutes on 2 cores.
# Knobs (environment): OUT (default study-out), COUNT, EPOCHS, SWEEP_EPOCHS, QAT_EPOCHS,
# IMAGE_SIZE, BATCH, THREADS, LAYERS.
set -euo pipefail
cd "$(dirname "$0")/.."
OUT=${OUT:-study-out}
COUNT=${COUNT:-600}
EPOCHS=${EPOCHS:-12}
SWEEP_EPOCHS=${SWEEP_EPOCHS:-1}
QAT_EPOCHS=${QAT_EPOCHS:-3}
IMAGE_SIZE=${IMAGE_SIZE:-64x64}
BATCH=${BATCH:-16}
THREADS=${THREADS:-0}
LAYERS=${LAYERS:-0-51}

scripts/setup-deps.sh
scripts/build.sh --target spacequant_cli
SQ=${BUILD_DIR:-build}/spacequant
common=(--batch "$BATCH" --threads "$THREADS")

mkdir -p "$OUT"
start=$(date +%s)
stamp() { echo "   ($(( $(date +%s) - start )) s so far)"; }
echo "== 1/6 render $COUNT training images"
"$SQ" render --out "$OUT/data" --count "$COUNT" --test-count $((COUNT / 10)) --size 320x200 \
  --distance 4,12 --orientation-spread 60 --seed 11 --force
echo "== 2/6 Float32 model: $EPOCHS epochs at $IMAGE_SIZE"
"$SQ" train --data "$OUT/data" --out "$OUT/float" --epochs "$EPOCHS" --image-size "$IMAGE_SIZE" --ori-bins 8 \
  --milestones 0.6,0.85 "${common[@]}" --force
stamp
echo "== 3/6 sensitivity sweep: layers $LAYERS binarized one at a time in int8, $SWEEP_EPOCHS epoch(s) of QAT each"
"$SQ" sensitivity run --data "$OUT/data" --init "$OUT/float/best.pt" --out "$OUT/sweep" --layers "$LAYERS" \
  --probe weight:1 --base int8 --epochs "$SWEEP_EPOCHS" --milestones 0.9 --calib-steps 4 "${common[@]}"
stamp
echo "== 4/6 figures, results.csv and the ranking"
"$SQ" sensitivity plot "$OUT/sweep"
"$SQ" sensitivity merge "$OUT/sweep"
echo "== 5/6 allocation: the paper's rule, and the least predicted loss in the paper preset's weight memory"
"$SQ" allocate --sensitivity "$OUT/sweep" --policy paper --out "$OUT/bits_paper_rule.json" --force --allow-partial | tail -2
"$SQ" allocate --sensitivity "$OUT/sweep" --policy budget --budget-of paper --out "$OUT/bits_budget.json" \
  --force --allow-partial | tail -2
echo "== 6/6 QAT of the allocated configs: $QAT_EPOCHS epochs each"
for cfg in paper_rule budget; do
  "$SQ" train --data "$OUT/data" --out "$OUT/qat_$cfg" --bits "$OUT/bits_$cfg.json" --init "$OUT/float/best.pt" \
    --epochs "$QAT_EPOCHS" --milestones 0.7 --lr 0.001 --image-size "$IMAGE_SIZE" --ori-bins 8 "${common[@]}" --force \
    | tail -1
done
echo
echo "study finished in $(( $(date +%s) - start )) s. Results:"
echo "  $OUT/sweep/results.jsonl, results.csv, report.md   the sweep and its ranking"
echo "  $OUT/sweep/esa_vs_{index,params,macs}.png          the figures"
echo "  $OUT/bits_paper_rule.json, $OUT/bits_budget.json    allocated bit widths"
echo "  $OUT/qat_*/metrics.csv                             QAT of the allocations"
