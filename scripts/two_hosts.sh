#!/usr/bin/env bash
# Two hosts on one machine, for data-parallel training across a real (virtual) network:
# two network namespaces joined by a veth pair, each with an address that exists only
# inside it and a hosts file (/etc/netns/NS/hosts, which `ip netns exec` mounts over
# /etc/hosts) in which the node names resolve. Needs root (or CAP_NET_ADMIN) and
# iproute2. tests/distributed/test_two_hosts.cpp uses it; it is also an example of
# launching spacequant on two nodes.
#
#   scripts/two_hosts.sh up NAME [SUBNET]   create namespaces NAME-a (10.231.0.1, host
#                                           names NAME-a and NAME1) and NAME-b
#                                           (10.231.0.2, NAME-b and NAME2); SUBNET
#                                           defaults to 10.231.0
#   scripts/two_hosts.sh down NAME          remove them (idempotent)
#   scripts/two_hosts.sh demo [BIN]         up, a 2-epoch training of rank 0 on NAME-a and
#                                           rank 1 on NAME-b over a tiny synthetic
#                                           dataset, torchrun's variables, then down
#
# What a launcher sets on each host, as the demo does (torchrun's variables):
#   host a:  RANK=0 WORLD_SIZE=2 LOCAL_RANK=0 LOCAL_WORLD_SIZE=1 MASTER_ADDR=10.231.0.1 MASTER_PORT=29500
#   host b:  RANK=1 WORLD_SIZE=2 LOCAL_RANK=0 LOCAL_WORLD_SIZE=1 MASTER_ADDR=10.231.0.1 MASTER_PORT=29500
# or SLURM's (srun sets them): SLURM_PROCID, SLURM_NTASKS=2, SLURM_LOCALID=0,
# SLURM_NTASKS_PER_NODE=1(x2), SLURM_JOB_NODELIST=NAME[1-2] -> master NAME1.
# Gloo binds to the address that routes to the master (GLOO_SOCKET_IFNAME overrides).
set -euo pipefail
cd "$(dirname "$0")/.."

die() { echo "two_hosts.sh: $*" >&2; exit 2; }
cmd="${1:-}"
name=sqdemo
if [[ "$cmd" == up || "$cmd" == down ]]; then
  name="${2:-}"
  [[ "$name" =~ ^[A-Za-z0-9_]{1,10}$ ]] || die "NAME '$name': 1 to 10 letters, digits or _ (interface names are short)"
fi

down() {
  for ns in "$name-a" "$name-b"; do
    ip netns del "$ns" 2>/dev/null || true
    rm -rf "/etc/netns/$ns"
  done
}

up() {
  local subnet="${1:-10.231.0}"
  [[ "$subnet" =~ ^[0-9]+\.[0-9]+\.[0-9]+$ ]] || die "SUBNET '$subnet': three numbers, e.g. 10.231.0"
  command -v ip >/dev/null || die "ip (iproute2) is not installed"
  down
  trap 'down' ERR
  ip netns add "$name-a"
  ip netns add "$name-b"
  ip link add "${name}va" type veth peer name "${name}vb"
  ip link set "${name}va" netns "$name-a"
  ip link set "${name}vb" netns "$name-b"
  local i=1
  for side in a b; do
    local ns="$name-$side"
    ip -n "$ns" addr add "$subnet.$i/24" dev "${name}v$side"
    ip -n "$ns" link set "${name}v$side" up
    ip -n "$ns" link set lo up
    mkdir -p "/etc/netns/$ns"
    printf '127.0.0.1 localhost\n%s.1 %s-a %s1\n%s.2 %s-b %s2\n' "$subnet" "$name" "$name" "$subnet" "$name" "$name" \
      >"/etc/netns/$ns/hosts"
    i=$((i + 1))
  done
  trap - ERR
  echo "two_hosts.sh: $name-a ($subnet.1) and $name-b ($subnet.2) are up"
}

demo() {
  local bin="${1:-build/spacequant}"
  [[ -x "$bin" ]] || die "spacequant binary '$bin' not found (build it first: scripts/build.sh)"
  work="$(mktemp -d)"  # global: the EXIT trap removes it
  trap 'down; rm -rf "$work"' EXIT
  up
  "$bin" render --out "$work/data" --count 24 --size 128x80 --seed 3 >/dev/null
  local args=(train --data "$work/data" --out "$work/run" --width-mult 0.25 --ori-bins 4 --image-size 48x64
              --batch 4 --epochs 2 --no-augment --threads 1 --workers 1 --dist-timeout 60)
  local env_common="WORLD_SIZE=2 LOCAL_RANK=0 LOCAL_WORLD_SIZE=1 MASTER_ADDR=10.231.0.1 MASTER_PORT=29500"
  ip netns exec "$name-a" env $env_common RANK=0 "$bin" "${args[@]}" >"$work/rank0.log" 2>&1 &
  local r0=$!
  ip netns exec "$name-b" env $env_common RANK=1 "$bin" "${args[@]}" >"$work/rank1.log" 2>&1 &
  local r1=$! rc=0
  wait "$r0" || rc=1
  wait "$r1" || rc=1
  grep -h "data parallel: rank" "$work/rank0.log" "$work/rank1.log" || true
  [[ $rc -eq 0 ]] || { tail -5 "$work/rank0.log" "$work/rank1.log" >&2; die "a rank failed"; }
  echo "two_hosts.sh: rank 0 wrote $(ls "$work/run" | tr '\n' ' ')"
}

case "$cmd" in
  up) up "${3:-}" ;;
  down) down ;;
  demo) demo "${2:-}" ;;
  -h|--help|"") sed -n '2,23p' "$0" | sed 's/^# \{0,1\}//'; [[ -n "$cmd" ]] ;;
  *) die "unknown command '$cmd' (up, down, demo)" ;;
esac
