# Sourced by the bench scripts: the binary and the output file from the environment
# (SPACEQUANT, OUT; relative paths are taken from where the script was started), then
# the repository as the working directory; die and need_val for option parsing.
#   source "$(dirname "$0")/common.sh" NAME DEFAULT_OUT
bench_name="$1"
caller="$PWD"
abs() { case "$1" in /*) printf '%s' "$1" ;; *) printf '%s/%s' "$caller" "$1" ;; esac; }
SQ="${SPACEQUANT:+$(abs "$SPACEQUANT")}"
OUT="${OUT:+$(abs "$OUT")}"
cd "$(dirname "${BASH_SOURCE[0]}")/.."
SQ="${SQ:-build/spacequant}"
OUT="${OUT:-$2}"
PY=/usr/bin/python3
die() { echo "$bench_name: $*" >&2; exit 2; }
need_val() { [[ $# -ge 2 && -n "$2" ]] || die "$1 needs a value"; }
