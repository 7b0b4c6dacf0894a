#!/usr/bin/env bash
# Training throughput when processes share the cores: 1, 2 and 3 identical training
# processes started together on the same CPUs, for each way of running them, and what
# each keeps of its solo throughput.
#
#   bench/contention.sh [--procs 1,2,3] [--steps N] [--warmup W] [--batch B]
#                       [--image-size HxW] [--width-mult W] [--bits CFG]
#                       [--configs spacequant,before,threads1,pytorch]
#
# Defaults: --procs 1,2,3 --steps 30 --warmup 2 --batch 16 --image-size 64x64
# --width-mult 0.5 --bits paper. Configurations:
#   spacequant  `spacequant bench train-step --bits CFG`, as shipped (its default threads
#               and OpenMP waiting, src/util/openmp_wait.h)
#   before      the same with SPACEQUANT_OMP_DEFAULTS=0: libgomp's own waiting, as
#               before issue 30
#   threads1    the same as shipped with --threads 1
#   pytorch     bench/pytorch_steps.py train-step float, PyTorch's default threads
#               (Debian's python3-torch, libgomp's defaults, the binary's tcmalloc preloaded)
#   passive     spacequant with the user's OMP_WAIT_POLICY=PASSIVE (threads sleep at once)
#   spin:N      spacequant with the user's GOMP_SPINCOUNT=N
# (passive and spin:N are how spacequant's own setting was chosen; see bench/README.md)
# Each process prints its median step (bench's JSON); a process's throughput is
# batch / median, and "kept" is the mean over the concurrent processes divided by the
# same configuration's solo figure (a fair share of C CPUs among N processes each
# wanting C is 1/N). Environment: SPACEQUANT (binary, default build/spacequant), OUT
# (JSON lines, default bench/contention-out.jsonl). Benchmark on an otherwise idle
# machine: anything else running is one more process.
set -euo pipefail
# shellcheck source=bench/common.sh
source "$(dirname "$0")/common.sh" contention.sh bench/contention-out.jsonl
procs=1,2,3 steps=30 warmup=2 batch=16 size=64x64 width=0.5 bits=paper configs=spacequant,before,threads1,pytorch
while [[ $# -gt 0 ]]; do
  case "$1" in
    --procs) need_val "$@"; procs="$2"; shift 2 ;;
    --steps) need_val "$@"; steps="$2"; shift 2 ;;
    --warmup) need_val "$@"; warmup="$2"; shift 2 ;;
    --batch) need_val "$@"; batch="$2"; shift 2 ;;
    --image-size) need_val "$@"; size="$2"; shift 2 ;;
    --width-mult) need_val "$@"; width="$2"; shift 2 ;;
    --bits) need_val "$@"; bits="$2"; shift 2 ;;
    --configs) need_val "$@"; configs="$2"; shift 2 ;;
    -h|--help) sed -n '2,27p' "$0" | sed 's/^# \{0,1\}//'; exit 0 ;;
    *) die "unknown argument '$1' (see --help)" ;;
  esac
done
[[ "$procs" =~ ^[1-9][0-9]*(,[1-9][0-9]*)*$ ]] || die "--procs must be a list of counts like 1,2,3, got '$procs'"
for v in steps warmup batch; do [[ "${!v}" =~ ^[0-9]+$ ]] || die "--$v must be a non-negative integer, got '${!v}'"; done
[[ "$size" =~ ^[0-9]+x[0-9]+$ ]] || die "--image-size must be HxW, got '$size'"
[[ -x "$SQ" ]] || die "spacequant binary '$SQ' not found (build it, or set SPACEQUANT=path)"
IFS=, read -r -a proc_list <<<"$procs"
IFS=, read -r -a config_list <<<"$configs"
for c in "${config_list[@]}"; do
  case "$c" in spacequant|before|threads1|passive) ;; spin:[0-9]*) ;;
    pytorch) [[ -x "$PY" ]] || die "pytorch needs $PY with python3-torch" ;;
    *) die "--configs: unknown '$c' (allowed: spacequant, before, threads1, pytorch, passive, spin:N)" ;; esac
done
PRELOAD="$(ldd "$SQ" | awk '/tcmalloc/ {print $3; exit}')"

sq_args=(bench train-step --bits "$bits" --batch "$batch" --image-size "$size" --width-mult "$width"
         --steps "$steps" --warmup "$warmup")
py_args=(bench/pytorch_steps.py --what train-step --bits float --threads 0 --batch "$batch" --image-size "$size"
         --width-mult "$width" --steps "$steps" --warmup "$warmup")
# One process of configuration $1, its JSON line on stdout. The user's OpenMP settings
# are cleared so that every configuration runs as it would on a fresh shell.
one() {
  local clean=(env -u OMP_WAIT_POLICY -u GOMP_SPINCOUNT -u OMP_NUM_THREADS -u SPACEQUANT_OMP_DEFAULTS -u SPACEQUANT_OMP_DEFAULTS_SET)
  case "$1" in
    spacequant) "${clean[@]}" "$SQ" "${sq_args[@]}" ;;
    before) "${clean[@]}" SPACEQUANT_OMP_DEFAULTS=0 "$SQ" "${sq_args[@]}" ;;
    threads1) "${clean[@]}" "$SQ" "${sq_args[@]}" --threads 1 ;;
    pytorch) "${clean[@]}" ${PRELOAD:+LD_PRELOAD="$PRELOAD"} "$PY" "${py_args[@]}" ;;
    passive) "${clean[@]}" OMP_WAIT_POLICY=PASSIVE "$SQ" "${sq_args[@]}" ;;
    spin:*) "${clean[@]}" GOMP_SPINCOUNT="${1#spin:}" "$SQ" "${sq_args[@]}" ;;
  esac
}

mkdir -p "$(dirname "$OUT")"
tmp="$OUT.tmp.$$" work="$(mktemp -d)"
trap 'rm -rf "$tmp" "$work"' EXIT
: >"$tmp"
for c in "${config_list[@]}"; do
  for n in "${proc_list[@]}"; do
    echo "contention.sh: $c x $n" >&2
    pids=()
    for ((i = 0; i < n; i++)); do
      one "$c" >"$work/$c.$n.$i.json" 2>"$work/$c.$n.$i.err" &
      pids+=($!)
    done
    for ((i = 0; i < n; i++)); do
      wait "${pids[$i]}" || { cat "$work/$c.$n.$i.err" >&2; die "$c x $n: process $i failed"; }
      "$PY" -c 'import json, sys; j = json.loads(open(sys.argv[1]).read().strip().splitlines()[-1]); j.update(config=sys.argv[2], procs=int(sys.argv[3]), proc=int(sys.argv[4])); print(json.dumps(j))' \
        "$work/$c.$n.$i.json" "$c" "$n" "$i" >>"$tmp"
    done
  done
done
mv "$tmp" "$OUT"

"$PY" - "$OUT" "${proc_list[@]}" <<'EOF'
import json, sys
rows = [json.loads(l) for l in open(sys.argv[1])]
procs = [int(p) for p in sys.argv[2:]]
names = {"spacequant": "spacequant (as shipped)", "before": "spacequant, libgomp's waiting (before)",
         "threads1": "spacequant --threads 1", "pytorch": "PyTorch float, its default threads",
         "passive": "spacequant, OMP_WAIT_POLICY=PASSIVE"}
print("| configuration | threads at the end (%s processes) | solo images/s | " % "/".join(map(str, procs)) + " | ".join("%d processes: images/s each (kept)" % n for n in procs if n > 1) + " |")
print("|---|---|---|" + "---|" * sum(1 for n in procs if n > 1))
for c in dict.fromkeys(r["config"] for r in rows):
    def ips(n):
        rs = [r["images_per_s"] for r in rows if r["config"] == c and r["procs"] == n]
        return sum(rs) / len(rs) if rs else None
    solo = ips(1)
    threads = "/".join("-".join(sorted({str(r["threads"]) for r in rows if r["config"] == c and r["procs"] == n})) for n in procs)
    cells = []
    for n in procs:
        if n == 1:
            continue
        v = ips(n)
        cells.append("-" if v is None else "%.1f (%.0f%%)" % (v, 100 * v / solo) if solo else "%.1f" % v)
    name = names.get(c, "spacequant, GOMP_SPINCOUNT=" + c[5:] if c.startswith("spin:") else c)
    print("| %s | %s | %s | %s |" % (name, threads, "%.1f" % solo if solo else "-", " | ".join(cells)))
EOF
echo "contention.sh: JSON lines in $OUT" >&2
