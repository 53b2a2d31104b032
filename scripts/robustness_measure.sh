#!/usr/bin/env bash
# The push measurements behind docs/robustness.md: every shipped residual checkpoint
# (α = 0.05, 0.1, 0.2, 0.5), vanilla TRPO and the prior alone, without pushes (the operating
# point) and at 20 N from each direction and at random; residual and vanilla also at 10 and
# 40 N at random. Episodes 0..E-1 (seeds 0..E-1). One JSON report per run in OUT.
#
#   scripts/robustness_measure.sh [--episodes E] [--threads T] [--out DIR]
set -euo pipefail
cd "$(dirname "$0")/.."
episodes=30
threads=2
out=results/robustness
while [[ $# -gt 0 ]]; do
  case "$1" in
    --episodes) episodes="$2"; shift 2 ;;
    --threads) threads="$2"; shift 2 ;;
    --out) out="$2"; shift 2 ;;
    *) echo "unknown option $1" >&2; exit 2 ;;
  esac
done
mkdir -p "$out"
actor=target/release/actor
ck=results/checkpoints
declare -A source=(
  [residual]="--checkpoint $ck/residual_trpo.ckpt"
  [vanilla]="--checkpoint $ck/vanilla_trpo.ckpt"
  [alpha_0.05]="--checkpoint $ck/alpha_0.05.ckpt"
  [alpha_0.1]="--checkpoint $ck/alpha_0.1.ckpt"
  [alpha_0.5]="--checkpoint $ck/alpha_0.5.ckpt"
  [prior]="--checkpoint $ck/residual_trpo.ckpt --prior-only"
)
run() { # name file args...
  local name="$1" file="$2"; shift 2
  if [[ -s "$out/$file" ]]; then return; fi
  echo "$name -> $out/$file" >&2
  # shellcheck disable=SC2086
  "$actor" eval ${source[$name]} --episodes "$episodes" --threads "$threads" "$@" \
    | tail -n 1 > "$out/$file.tmp"
  mv "$out/$file.tmp" "$out/$file"
}
for name in residual vanilla alpha_0.05 alpha_0.1 alpha_0.5 prior; do
  run "$name" "${name}_nopush.json"
  for dir in random forward backward left right; do
    run "$name" "${name}_20N_${dir}.json" --push-newtons 20 --push-direction "$dir"
  done
done
for name in residual vanilla; do
  for f in 10 40; do
    run "$name" "${name}_${f}N_random.json" --push-newtons "$f"
  done
done
for name in alpha_0.5 prior; do
  run "$name" "${name}_40N_random.json" --push-newtons 40
done
