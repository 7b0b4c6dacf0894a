#!/usr/bin/env bash
# spacequant vs PyTorch (eager, Debian's python3-torch) on the same machine, back to back.
#
#   bench/compare.sh [--batch B] [--image-size HxW] [--threads T] [--steps N]
#                    [--warmup W] [--ori-bins N] [--quick]
#
# Defaults: --batch 8 --image-size 240x240 --threads 2 --steps 10 --warmup 2
# --ori-bins 16. --quick = --batch 2 --image-size 64x64 --steps 2 --warmup 1 (smoke
# test; options after it override it). Environment: SPACEQUANT (the binary; default
# build/spacequant in the repository), OUT (the collected JSON lines, written
# atomically; default bench/compare-out.jsonl in the repository). Relative paths given
# in SPACEQUANT / OUT are taken from the directory the script was started in.
#
# Runs, each its own process, in this order:
#   1. PyTorch    train-step float        (bench/pytorch_steps.py)
#   2. PyTorch    train-step qat          (eager-mode QAT, see pytorch_steps.py)
#   3. PyTorch    infer float
#   4. spacequant bench train-step --bits float
#   5. spacequant bench train-step --bits paper
#   6. spacequant bench infer --bits float
#   7. spacequant bench infer --bits paper --engine int
#   8. spacequant bench infer --bits int8 --engine int
#   9. spacequant bench infer --bits paper               (the exact evaluation: what eval runs)
#  10. spacequant bench infer --bits paper --engine fake-quant  (training's forward)
# Each prints one JSON line; they are collected into $OUT, and a Markdown table with
# ratio lines goes to stdout (progress and the runs' stderr go to stderr). A run that
# fails is reported and left out (its ratios print as "-"); the script then exits 1.
# Python (/usr/bin/python3) is used for the PyTorch runs and the table only; the
# product itself needs none. The PyTorch runs get the allocator the spacequant binary
# links (LD_PRELOAD of its tcmalloc), so the comparison is like with like; set
# PYTORCH_PRELOAD= (empty) to run them on glibc malloc instead.
set -euo pipefail
usage() { sed -n '2,27p' "$0" | sed 's/^# \{0,1\}//'; }
# shellcheck source=bench/common.sh
source "$(dirname "$0")/common.sh" compare.sh bench/compare-out.jsonl
batch=8 size=240x240 threads=2 steps=10 warmup=2 bins=16

while [[ $# -gt 0 ]]; do
  case "$1" in
    --batch) need_val "$@"; batch="$2"; shift 2 ;;
    --image-size) need_val "$@"; size="$2"; shift 2 ;;
    --threads) need_val "$@"; threads="$2"; shift 2 ;;
    --steps) need_val "$@"; steps="$2"; shift 2 ;;
    --warmup) need_val "$@"; warmup="$2"; shift 2 ;;
    --ori-bins) need_val "$@"; bins="$2"; shift 2 ;;
    --quick) batch=2 size=64x64 steps=2 warmup=1; shift ;;
    -h|--help) usage; exit 0 ;;
    *) die "unknown argument '$1' (see --help)" ;;
  esac
done
for v in batch threads steps warmup bins; do
  [[ "${!v}" =~ ^[0-9]+$ ]] || die "--${v/bins/ori-bins} must be a non-negative integer, got '${!v}'"
done
[[ "$size" =~ ^[0-9]+x[0-9]+$ ]] || die "--image-size must be HxW, got '$size'"

[[ -x "$PY" ]] || die "$PY not found (the PyTorch runs need Debian's python3-torch and python3-torchvision)"
"$PY" -c 'import torch, torchvision' 2>/dev/null ||
  die "$PY cannot import torch and torchvision (apt-get install python3-torch python3-torchvision)"
[[ -f "$SQ" && -x "$SQ" ]] || die "spacequant binary '$SQ' not found or not executable (build it, or set SPACEQUANT=path)"

if [[ -z "${PYTORCH_PRELOAD+set}" ]]; then
  PYTORCH_PRELOAD="$(ldd "$SQ" | awk '/tcmalloc/ {print $3; exit}')"
fi
pytorch() { env ${PYTORCH_PRELOAD:+LD_PRELOAD="$PYTORCH_PRELOAD"} "$PY" bench/pytorch_steps.py "$@"; }

common=(--batch "$batch" --image-size "$size" --threads "$threads" --steps "$steps" --warmup "$warmup" --ori-bins "$bins")
mkdir -p "$(dirname "$OUT")"
tmp="$OUT.tmp.$$"
trap 'rm -f "$tmp"' EXIT
: >"$tmp"
failed=0 i=0 total=8
run() {  # run CMD...: one benchmark process; its JSON line goes to $tmp
  i=$((i + 1))
  local cmd=("$@" "${common[@]}") line
  echo "[$i/$total] ${cmd[*]}" >&2
  if ! line="$("${cmd[@]}" | grep '^{' | tail -n 1)" || [[ -z "$line" ]] ||
     ! "$PY" -c 'import json, sys; json.loads(sys.argv[1])' "$line" 2>/dev/null; then
    echo "compare.sh: run $i failed or printed no JSON line: ${cmd[*]}" >&2
    failed=1
    return 0
  fi
  echo "$line" >&2
  printf '%s\n' "$line" >>"$tmp"
}
run pytorch --what train-step --bits float
run pytorch --what train-step --bits qat
run pytorch --what infer --bits float
run "$SQ" bench train-step --bits float
run "$SQ" bench train-step --bits paper
run "$SQ" bench infer --bits float
run "$SQ" bench infer --bits paper --engine int
run "$SQ" bench infer --bits int8 --engine int
run "$SQ" bench infer --bits paper
run "$SQ" bench infer --bits paper --engine fake-quant
mv "$tmp" "$OUT"
trap - EXIT
echo "compare.sh: wrote $OUT" >&2

"$PY" - "$OUT" <<'EOF'
import json, sys

rows = [json.loads(l) for l in open(sys.argv[1]) if l.strip()]

def label(r):
    if r.get("engine") == "pytorch":
        who, extra = "PyTorch", ""
    else:
        who = "spacequant"
        extra = {"int": " (int engine, %s)" % r.get("int_path", ""), "fake-quant": " (fake-quant forward)"}.get(
            r.get("engine"), " (exact evaluation)" if r["what"] == "infer" and r["bits"] != "float" else "")
    return "%s %s %s%s" % (who, r["what"], r["bits"], extra)

def find(engine, what, bits):
    for r in rows:
        e = r.get("engine")
        if (e == "pytorch") == (engine == "pytorch") and r["what"] == what and r["bits"] == bits \
                and (engine == "pytorch" or e == engine):
            return r
    return None

if rows:
    r0 = rows[0]
    print("batch %s, image %s, threads %s, steps %s (median of the timed steps)\n"
          % (r0["batch"], r0["image_size"], r0["threads"], r0["steps"]))
print("| run | median s | images/s | peak RSS MB | allocator |")
print("|---|---|---|---|---|")
for r in rows:
    print("| %s | %.3f | %.2f | %.0f | %s |" % (label(r), r["median_s"], r["images_per_s"], r["peak_rss_mb"],
                                            r.get("allocator", "-")))
print()

def ratio(text, num, den, speed=False):
    if num is None or den is None:
        print("- %s: -" % text)
    elif speed:  # den / num: how many times faster than the reference
        print("- %s: %.2fx speed vs float infer (%.3f s / %.3f s)"
              % (text, den["median_s"] / num["median_s"], den["median_s"], num["median_s"]))
    else:
        print("- %s: %.2fx time (%.3f s / %.3f s)"
              % (text, num["median_s"] / den["median_s"], num["median_s"], den["median_s"]))

pt_train = find("pytorch", "train-step", "float")
pt_qat = find("pytorch", "train-step", "qat")
pt_inf = find("pytorch", "infer", "float")
sq_train = find("torch", "train-step", "float")
sq_qat = find("torch", "train-step", "paper")
sq_inf = find("torch", "infer", "float")
sq_int_paper = find("int", "infer", "paper")
sq_int_int8 = find("int", "infer", "int8")
sq_exact_paper = find("torch", "infer", "paper")
sq_fake_paper = find("fake-quant", "infer", "paper")
ratio("spacequant float train-step / PyTorch float train-step", sq_train, pt_train)
ratio("PyTorch QAT train-step / PyTorch float train-step", pt_qat, pt_train)
ratio("spacequant QAT (paper) train-step / spacequant float train-step", sq_qat, sq_train)
ratio("spacequant int engine (paper) infer", sq_int_paper, sq_inf, speed=True)
ratio("spacequant int engine (int8) infer", sq_int_int8, sq_inf, speed=True)
ratio("spacequant float infer / PyTorch float infer", sq_inf, pt_inf)
ratio("spacequant exact evaluation (paper) / fake-quant forward (paper)", sq_exact_paper, sq_fake_paper)
EOF
exit "$failed"
