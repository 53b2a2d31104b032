#!/usr/bin/env bash
# Issue 23's experiments (ours, beyond the paper): train the commanded configs and the gait
# configs, evaluate the commanded ones over the command grid and the gaits with the gait
# classifier, and write the raw outputs under OUT (default results).
#
#   scripts/commands_gaits.sh [--command-steps N] [--gait-steps N] [--seeds "0 1 2"]
#                             [--gaits "trot pace bound pronk walk"] [--commanded "residual_trpo_commanded vanilla_trpo_commanded"]
#                             [--runs-dir DIR] [--out DIR] [--grid-episodes E] [--episodes E]
#
# Outputs: OUT/commands/<config>_seed<k>/{metrics.csv,grid.json,grid.md} and
# OUT/gaits/<gait>_seed<k>/{metrics.csv,eval.json}. Trainings run under nice -n 5; a run
# directory with a checkpoint is not trained again. The issue's budgets are 5M steps (commands)
# and 2M (gaits) with 3 seeds; the defaults here are those.
set -euo pipefail
command_steps=5000000
gait_steps=2000000
seeds="0 1 2"
gaits="trot pace bound pronk walk"
commanded="residual_trpo_commanded vanilla_trpo_commanded"
runs_dir=runs/commands_gaits
out=results
grid_episodes=3  # 3 x 36 = 108 episodes per checkpoint (the issue asks for 100)
episodes=100
while [ $# -gt 0 ]; do
  case "$1" in
    --command-steps) command_steps=$2; shift 2 ;;
    --gait-steps) gait_steps=$2; shift 2 ;;
    --seeds) seeds=$2; shift 2 ;;
    --gaits) gaits=$2; shift 2 ;;
    --commanded) commanded=$2; shift 2 ;;
    --runs-dir) runs_dir=$2; shift 2 ;;
    --out) out=$2; shift 2 ;;
    --grid-episodes) grid_episodes=$2; shift 2 ;;
    --episodes) episodes=$2; shift 2 ;;
    *) echo "unknown argument $1" >&2; exit 2 ;;
  esac
done
cd "$(dirname "$0")/.."
bin=target/release
cargo build --release --workspace --bins
train() { # config_path steps run_dir
  # 2 actors x the config's trpo.steps_per_actor (its batch_steps without one)
  local batch
  batch=$(python3 -c 'import sys, tomllib; t = tomllib.load(open(sys.argv[1], "rb"))["trpo"]; print(2 * t["steps_per_actor"] if "steps_per_actor" in t else t.get("batch_steps", 800))' "$1")
  local iters=$(( ($2 + batch - 1) / batch ))
  if [ -f "$3/checkpoint.ckpt" ]; then return; fi
  nice -n 5 "$bin/learner" train --config "$1" --seed "$4" --iterations "$iters" --actors 2 \
    --run-dir "$3" --progress-every 30
}
for c in $commanded; do
  for s in $seeds; do
    run="$runs_dir/${c}_seed$s"
    train "configs/$c.toml" "$command_steps" "$run" "$s"
    dest="$out/commands/${c}_seed$s"
    mkdir -p "$dest"
    cp "$run/metrics.csv" "$dest/"
    nice -n 5 "$bin/actor" eval --checkpoint "$run/checkpoint.ckpt" --command-grid \
      --grid-episodes "$grid_episodes" --grid-out "$dest" > /dev/null
  done
done
for g in $gaits; do
  for s in $seeds; do
    run="$runs_dir/gait_${g}_seed$s"
    train "configs/gaits/$g.toml" "$gait_steps" "$run" "$s"
    dest="$out/gaits/${g}_seed$s"
    mkdir -p "$dest"
    cp "$run/metrics.csv" "$dest/"
    nice -n 5 "$bin/actor" eval --checkpoint "$run/checkpoint.ckpt" --episodes "$episodes" \
      --plots "$dest" > "$dest/eval.json"
  done
done
