#!/usr/bin/env bash
# Does the allocation beat maps of the same cost chosen without the sensitivities? On
# the demo's synthetic data (rendered here unless $OUT/data exists): a Float32 model at
# 96x96, the Hessian sensitivity of all 52 layers, then for each budget fraction of the
# paper map's weight memory the allocation and its controls of equal cost (uniform maps
# that fit, $RANDOM_MAPS random maps within 1% of the budget, the reversed allocation;
# at fraction 1 also the paper map), all compared by `compare-maps` with $SEEDS paired
# seeds on the labelled test split. Resumable: run it again and it continues.
# Knobs (environment): OUT (pareto-out), COUNT (2000), FRACTIONS ("1.0 0.7"), SEEDS (3),
# RANDOM_MAPS (3), SHUFFLED_MAPS (0: allocations with permuted sensitivities), EPOCHS (QAT epochs a run, 3), FLOAT_EPOCHS (8), CANDIDATES (2,3,4,6,8),
# METHOD (hessian), THREADS (0: from the CPUs).
set -euo pipefail
cd "$(dirname "$0")/.."
OUT=${OUT:-pareto-out}
COUNT=${COUNT:-2000}
FRACTIONS=${FRACTIONS:-1.0 0.7}
SEEDS=${SEEDS:-3}
RANDOM_MAPS=${RANDOM_MAPS:-3}
SHUFFLED_MAPS=${SHUFFLED_MAPS:-0}
EPOCHS=${EPOCHS:-3}
FLOAT_EPOCHS=${FLOAT_EPOCHS:-8}
CANDIDATES=${CANDIDATES:-2,3,4,6,8}
METHOD=${METHOD:-hessian}
THREADS=${THREADS:-0}

scripts/setup-deps.sh
scripts/build.sh --target spacequant_cli
SQ=${BUILD_DIR:-build}/spacequant
COMMON=(--image-size 96x96 --batch 16 --threads "$THREADS")
start=$(date +%s)

if [ ! -f "$OUT/data/train.json" ]; then
  echo "== render $COUNT training + $((COUNT / 10)) test images (the demo's scenario)"
  "$SQ" render --out "$OUT/data" --count "$COUNT" --test-count $((COUNT / 10)) --size 480x300 \
    --distance 4,12 --orientation-spread 60 --seed 7 --force
fi
if [ ! -f "$OUT/float/best.pt" ] || [ "$(wc -l < "$OUT/float/metrics.csv")" -le "$FLOAT_EPOCHS" ]; then
  echo "== Float32 training, $FLOAT_EPOCHS epochs"
  resume=(--force)
  [ -f "$OUT/float/last.pt" ] && resume=(--resume)
  "$SQ" train --data "$OUT/data" --out "$OUT/float" --ori-bins 8 --epochs "$FLOAT_EPOCHS" --lr 0.01 "${COMMON[@]}" \
    "${resume[@]}"
fi
echo "== $METHOD sensitivity of all 52 layers"
"$SQ" sensitivity run --data "$OUT/data" --init "$OUT/float/best.pt" --out "$OUT/sweep" --method "$METHOD" \
  --layers 0-51 --hessian-samples 64 --ptq-images 256 "${COMMON[@]}"
mkdir -p "$OUT/maps"
for f in $FRACTIONS; do
  echo "== budget: $f of the paper map's weight memory; the allocation and its controls"
  "$SQ" allocate --sensitivity "$OUT/sweep" --method "$METHOD" --policy budget --budget-of paper --budget-fraction "$f" \
    --candidates "$CANDIDATES" --uniform --random "$RANDOM_MAPS" --reversed --shuffled "$SHUFFLED_MAPS" \
    --out "$OUT/maps/b$f.json" --force
  maps="allocated=$OUT/maps/b$f.json"
  for m in "$OUT/maps/b${f}"_*.json; do
    name=$(basename "$m" .json)
    maps="$maps,${name#b${f}_}=$m"
  done
  [ "$f" = "1.0" ] && maps="$maps,paper=paper"
  resume=(--force)
  [ -f "$OUT/compare_b$f/config.json" ] && resume=(--resume)
  "$SQ" compare-maps --data "$OUT/data" --init "$OUT/float/best.pt" --out "$OUT/compare_b$f" --maps "$maps" \
    --seeds "$SEEDS" --epochs "$EPOCHS" --milestones 0.67 --report-split auto "${COMMON[@]}" "${resume[@]}"
done
dirs=""
for f in $FRACTIONS; do dirs="$dirs${dirs:+,}$OUT/compare_b$f"; done
"$SQ" pareto --compare "$dirs" --out "$OUT"
echo
cat "$OUT/pareto.md"
for f in $FRACTIONS; do
  echo "---- budget $f: $OUT/compare_b$f/report.md"
  cat "$OUT/compare_b$f/report.md"
done
echo "pareto finished in $(( $(date +%s) - start )) s"
