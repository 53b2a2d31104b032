#!/usr/bin/env bash
# Remote against local actors on this one machine (root): two network namespaces joined by
# a veth pair, each with its own /dev/shm and TMPDIR. Runs, alternately, REPEATS times:
#   local:  `learner train --actors 4` on the learner host;
#   remote: `learner train --actors 2` there plus `go1-bridge host --actors 2` on the other
#           host through `go1-bridge serve`;
# each for ITERS iterations of the given config, and prints one JSON line per run: the
# learner's summary (env steps, wall time) and, for remote runs, the host's link counters
# (bytes per env step, weights latency), and the per-actor env steps/s of its collection:
# the median over its iterations with a chunk from each of the 4 actors (past the first
# two) of batch_steps / collect_s / 4. Usage:
#   scripts/remote_bench.sh [CONFIG] [ITERS] [REPEATS]
set -euo pipefail
cd "$(dirname "$0")/.."
CFG=${1:-configs/residual_trpo.toml}
ITERS=${2:-20}
REPEATS=${3:-2}
B=${BIN_DIR:-target/release}
[ "$(id -u)" = 0 ] || { echo "remote_bench.sh: needs root (ip netns)" >&2; exit 2; }
# short paths: iceoryx2 socket paths under TMPDIR must fit in 108 bytes
D=$(mktemp -d /tmp/g1rb.XXXXXX)
L=g1bl$$; R=g1br$$
cleanup() {
  for ns in $L $R; do
    for p in $(ip netns pids $ns 2>/dev/null); do kill -9 "$p" 2>/dev/null || true; done
    ip netns del $ns 2>/dev/null || true
  done
  umount -l "$D/shm-l" "$D/shm-r" 2>/dev/null || true
  rm -rf "$D"
}
trap cleanup EXIT
ip netns add $L; ip netns add $R
ip link add g1bva$$ type veth peer name g1bvb$$
ip link set g1bva$$ netns $L; ip link set g1bvb$$ netns $R
ip -n $L addr add 10.214.0.1/24 dev g1bva$$; ip -n $R addr add 10.214.0.2/24 dev g1bvb$$
for ns in $L $R; do ip -n $ns link set lo up; done
ip -n $L link set g1bva$$ up; ip -n $R link set g1bvb$$ up
# each host's own tmpfs, bound on /dev/shm in each of its processes' mount namespace
mkdir -p "$D/shm-l" "$D/shm-r"
mount -t tmpfs -o mode=1777 tmpfs "$D/shm-l"; mount -t tmpfs -o mode=1777 tmpfs "$D/shm-r"
SHM='mount --bind "$G1_SHM" /dev/shm && exec "$@"'
on() {
  local ns=$1 tmp=$2; shift 2
  local shm=$D/shm-l; [ "$ns" = "$R" ] && shm=$D/shm-r
  G1_SHM=$shm TMPDIR=$tmp ip netns exec "$ns" sh -c "$SHM" sh "$@"
}
$B/go1-bridge credentials --out "$D/link.cred"
# per-actor env steps/s of a run's collection (metrics.csv), as JSON
per_actor() {
  python3 - "$1/metrics.csv" <<'PY'
import csv, json, statistics, sys
rows = list(csv.DictReader(open(sys.argv[1])))
r = [int(x["batch_steps"]) / float(x["collect_s"]) / 4 for x in rows[2:]
     if int(x["chunks"]) >= 4 and float(x["collect_s"]) > 0]
gap = max(float(x["logp_gap"]) for x in rows)
print(json.dumps({"rows": len(r), "per_actor_steps_per_s": statistics.median(r) if r else None,
                  "max_logp_gap": gap}))
PY
}
for i in $(seq 1 "$REPEATS"); do
  for mode in local remote; do
    run=$D/run-$mode-$i; lt=$D/l$i$mode; rt=$D/r$i$mode; mkdir -p "$lt" "$rt"
    if [ $mode = local ]; then
      on $L "$lt" $B/learner train --config "$CFG" --actors 4 --iterations "$ITERS" \
        --run-dir "$run" > "$D/l.out" 2> "$D/l.err" || { tail -5 "$D/l.err" >&2; exit 1; }
      echo "{\"mode\":\"local\",\"repeat\":$i,\"collect\":$(per_actor "$run"),\"learner\":$(tail -1 "$D/l.out")}"
    else
      on $L "$lt" $B/learner train --config "$CFG" --actors 2 --iterations "$ITERS" \
        --run-dir "$run" > "$D/l.out" 2> "$D/l.err" &
      lp=$!
      on $L "$lt" $B/go1-bridge serve --run-dir "$run" --listen tcp/10.214.0.1:7447 \
        --credentials "$D/link.cred" > /dev/null 2> "$D/s.err" &
      sp=$!
      on $R "$rt" $B/go1-bridge host --connect tcp/10.214.0.1:7447 --actors 2 \
        --credentials "$D/link.cred" --host-id 2 > "$D/h.out" 2> "$D/h.err" &
      hp=$!
      wait $lp || { tail -5 "$D/l.err" "$D/h.err" >&2; exit 1; }
      # the host leaves when the serving bridge tells it the run is over; a bridge that
      # failed cannot tell it, so the host is given 30 s and then stopped
      src=0; wait $sp || src=$?
      for _ in $(seq 60); do kill -0 $hp 2>/dev/null || break; sleep 0.5; done
      kill $hp 2>/dev/null || true; wait $hp || true
      [ $src = 0 ] || { echo "remote_bench.sh: go1-bridge serve failed (rc $src):" >&2; tail -5 "$D/s.err" >&2; exit 1; }
      echo "{\"mode\":\"remote\",\"repeat\":$i,\"collect\":$(per_actor "$run"),\"learner\":$(tail -1 "$D/l.out"),\"host\":$(tail -1 "$D/h.out")}"
    fi
  done
done
