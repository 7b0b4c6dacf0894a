#!/usr/bin/env bash
# Kill -9 campaign: starts each command on a tiny synthetic dataset, kills it with
# SIGKILL at a random moment (every third kill the moment a checkpoint or state file is
# being written: a *.tmp* file of an atomic write appears), resumes it to the end, and checks that the end
# state equals an uninterrupted run's:
#   train  (Float32)        last.pt's weight checksum and metrics.csv (less its seconds)
#   qat    (train --bits)   the same
#   sweep  (sensitivity run) the rows of results.jsonl as merged into results.csv (less seconds)
#   study                    report.md up to its stage times
# Usage: scripts/kill_campaign.sh [--kills K] [--commands train,qat,sweep,study]
#                                 [--out DIR] [--bin build/spacequant] [--seed S]
# K kills land in running processes (a run that ended first is retried, not counted).
# Prints one line per kill and a summary (also DIR/summary.md); exit 1 if any end state
# differs or a resume fails.
set -euo pipefail
cd "$(dirname "$0")/.."

KILLS=20
COMMANDS=train,qat,sweep,study
OUT=kill-campaign
BIN=build/spacequant
SEED=1
while [ $# -gt 0 ]; do
  case "$1" in
    --kills) KILLS="$2"; shift 2 ;;
    --commands) COMMANDS="$2"; shift 2 ;;
    --out) OUT="$2"; shift 2 ;;
    --bin) BIN="$2"; shift 2 ;;
    --seed) SEED="$2"; shift 2 ;;
    -h|--help) sed -n '2,15p' "$0"; exit 0 ;;
    *) echo "kill_campaign: unknown argument '$1' (see --help)" >&2; exit 2 ;;
  esac
done
[ -x "$BIN" ] || { echo "kill_campaign: '$BIN' is not an executable (build first: scripts/build.sh)" >&2; exit 2; }
[[ "$KILLS" =~ ^[0-9]+$ ]] || { echo "kill_campaign: --kills '$KILLS' is not a number" >&2; exit 2; }
RANDOM=$SEED
mkdir -p "$OUT"
OUT=$(cd "$OUT" && pwd)
DATA=$OUT/data
[ -f "$DATA/train.json" ] || "$BIN" render --out "$DATA" --count 40 --test-count 4 --size 160x100 --seed 5 \
  --distance 4,10 --orientation-spread 60 > /dev/null 2>&1
MODEL="--width-mult 0.25 --ori-bins 4 --image-size 48x64 --threads 1 --workers 1"

# The command line of a fresh start, of a resume, and the end state of run directory $1.
fresh() {
  case "$1" in
    train) echo "train --data $DATA --out $2 $MODEL --epochs 6 --batch 8 --milestones 0.8 --force" ;;
    qat) echo "train --data $DATA --out $2 $MODEL --bits w4a4 --init $OUT/train_reference/last.pt --epochs 4 --batch 8 --calib-steps 2 --force" ;;
    sweep) echo "sensitivity run --data $DATA --init $OUT/train_reference/last.pt --out $2 --layers 0,25,51 --baseline-repeats 1 --epochs 1 --batch 8 --calib-steps 2 --threads 1 --workers 1 --no-augment" ;;
    study) echo "study --data $DATA --out $2 --image-size 32x32 --width-mult 0.35 --ori-bins 4 --batch 8 --float-epochs 2 --qat-epochs 1 --sweep-epochs 1 --sweep-layers 0,4 --ptq-images 8 --hessian-samples 4 --target-fps 5000 --workers 1 --threads 1 --force" ;;
  esac
}
resume() {
  case "$1" in
    train|qat) if [ -f "$2/last.pt" ]; then echo "train --out $2 --resume --threads 1 --workers 1"; else fresh "$1" "$2"; fi ;;
    sweep) fresh "$1" "$2" ;;  # a sweep skips its finished rows
    study) if [ -f "$2/study.json" ]; then echo "study --out $2 --resume --workers 1 --threads 1"; else fresh "$1" "$2"; fi ;;
  esac
}
end_state() {
  case "$1" in
    train|qat) "$BIN" info --checkpoint "$2/last.pt" | grep weights_fnv1a; cut -d, -f1-6 "$2/metrics.csv" ;;
    sweep)  # the rows as the reader takes them (a line a kill cut short is skipped), less seconds
      "$BIN" sensitivity merge "$2" > /dev/null 2>&1
      awk -F, 'NR == 1 { for (i = 1; i <= NF; ++i) if ($i == "seconds") s = i }
               { line = ""; for (i = 1; i <= NF; ++i) if (i != s) line = line $i ","; print line }' "$2/results.csv" ;;
    study) sed '/^## Stage times/,$d' "$2/report.md" ;;
  esac
}

SUMMARY=$OUT/summary.md
{
  echo "| command | SIGKILLs | of them during a write | end state identical | differs or failed | runs that ended before their kill (not counted) |"
  echo "|---|---|---|---|---|---|"
} > "$SUMMARY"
status=0
for cmd in ${COMMANDS//,/ }; do
  case "$cmd" in train|qat|sweep|study) ;; *) echo "kill_campaign: command '$cmd': allowed: train, qat, sweep, study" >&2; exit 2 ;; esac
  if [ "$cmd" != train ] && [ ! -f "$OUT/train_reference/last.pt" ]; then
    "$BIN" $(fresh train "$OUT/train_reference") > "$OUT/train_reference.log" 2>&1
  fi
  ref=$OUT/${cmd}_reference
  rm -rf "$ref"
  t0=$(date +%s%N)
  "$BIN" $(fresh "$cmd" "$ref") > "$ref.log" 2>&1 || { echo "kill_campaign: the reference $cmd run failed ($ref.log)" >&2; exit 1; }
  ref_ms=$(( ($(date +%s%N) - t0) / 1000000 ))
  end_state "$cmd" "$ref" > "$ref.state"
  identical=0 failed=0 in_write=0 missed=0 trials=0 k=0
  # K delivered kills: a run that ended before its kill does not count (at most 3K trials).
  while [ $k -lt "$KILLS" ] && [ $trials -lt $((3 * KILLS)) ]; do
    trials=$((trials + 1))
    run=$OUT/${cmd}_kill
    rm -rf "$run"
    "$BIN" $(fresh "$cmd" "$run") > "$run.log" 2>&1 &
    pid=$!
    moment="random"
    if [ $(((k + 1) % 3)) -eq 0 ]; then
      # The moment a temporary file of an atomic write exists: kill inside the write.
      deadline=$(( $(date +%s%N) / 1000000 + ref_ms ))
      while kill -0 "$pid" 2> /dev/null && [ $(( $(date +%s%N) / 1000000 )) -lt $deadline ]; do
        if compgen -G "$run/*.tmp*" > /dev/null || compgen -G "$run/*/*.tmp*" > /dev/null ||
           compgen -G "$run/*/*/*.tmp*" > /dev/null; then moment="write"; break; fi
      done
    else
      at_ms=$(( (RANDOM % 80 + 5) * ref_ms / 100 ))
      sleep "$(printf '%d.%03d' $((at_ms / 1000)) $((at_ms % 1000)))"
    fi
    kill -9 "$pid" 2> /dev/null || moment="after-exit"
    wait "$pid" 2> /dev/null || true
    [ "$moment" = write ] && in_write=$((in_write + 1))
    if [ "$moment" = after-exit ]; then
      missed=$((missed + 1))
      ref_ms=$((ref_ms * 4 / 5))  # the reference ran slower than this run: aim earlier
      continue
    fi
    k=$((k + 1))
    if "$BIN" $(resume "$cmd" "$run") > "$run.resume.log" 2>&1 && end_state "$cmd" "$run" > "$run.state" 2> /dev/null &&
       cmp -s "$ref.state" "$run.state"; then
      identical=$((identical + 1)); verdict="identical"
    else
      failed=$((failed + 1)); verdict="DIFFERS"; status=1
      cp "$run.resume.log" "$OUT/${cmd}_failure_$k.log" 2> /dev/null || true
      diff "$ref.state" "$run.state" > "$OUT/${cmd}_failure_$k.diff" 2>&1 || true
    fi
    echo "kill_campaign: $cmd kill $k/$KILLS ($moment): $verdict"
  done
  [ $k -eq "$KILLS" ] || { echo "kill_campaign: $cmd: only $k of $KILLS kills landed in $trials trials" >&2; status=1; }
  echo "| $cmd | $k | $in_write | $identical | $failed | $missed |" >> "$SUMMARY"
done
cat "$SUMMARY"
echo "kill_campaign: summary in $SUMMARY"
exit $status
