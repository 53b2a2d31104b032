#!/usr/bin/env bash
# Issue 22's niced-starvation run: the learner and its actors at nice 19 beside BUSY busy
# loops at nice 0 (as beside a CI job or a colleague's build), ITERATIONS iterations of the
# paper config. Prints the run's summary line and, last, a JSON line with the wall time, the
# CPU time the run was given (learner and actors), its share of the machine, and the actors
# lost and killed. A starved actor must not be judged hung: the target is 0 killed.
#
#   scripts/starvation_run.sh [ITERATIONS=60] [BUSY=3] [RUN_DIR=runs/starvation]
set -euo pipefail
cd "$(dirname "$0")/.."
ITERATIONS=${1:-60}
BUSY=${2:-3}
RUN=${3:-runs/starvation}
rm -rf "$RUN"
pids=()
cleanup() { for p in "${pids[@]}"; do kill "$p" 2>/dev/null || true; done; }
trap cleanup EXIT
for _ in $(seq "$BUSY"); do
  bash -c 'while :; do :; done' &
  pids+=($!)
done
start=$(date +%s.%N)
# rusage of the learner and its reaped actors: user + system seconds
TIMEFORMAT='%U %S'
{ time nice -n 19 ./target/release/learner train --config configs/residual_trpo.toml \
    --iterations "$ITERATIONS" --actors 2 --run-dir "$RUN" --progress-every 30 \
    > "$RUN.summary.json" 2> "$RUN.stderr"; } 2> "$RUN.cpu"
end=$(date +%s.%N)
cleanup
tail -n 1 "$RUN.summary.json"
python3 - "$RUN" "$start" "$end" "$(nproc)" <<'EOF'
import json, sys
run, start, end, cores = sys.argv[1], float(sys.argv[2]), float(sys.argv[3]), int(sys.argv[4])
summary = json.loads(open(run + ".summary.json").read().strip().splitlines()[-1])
user, system = map(float, open(run + ".cpu").read().split()[-2:])
wall = end - start
print(json.dumps({
    "iterations": summary.get("iterations"),
    "wall_s": round(wall, 1),
    "cpu_s": round(user + system, 1),
    "cpu_share_of_machine": round((user + system) / (wall * cores), 4),
    "actors_lost": summary.get("actors_lost"),
    "actors_killed": summary.get("actors_killed"),
    "actor_restarts": summary.get("actor_restarts"),
}))
EOF
