#!/usr/bin/env bash
# The main job on a fresh machine: set up MuJoCo, build, train residual TRPO for a short
# budget (default 300 iterations = 240k env steps on 2 cores, about a minute), draw its
# learning curve and evaluate the final policy against the prior alone. The config is the
# paper's method with the lighter learner of configs/residual_trpo_scale.toml (the batch
# grows with the cores: actors x 400 steps); Table I uses configs/residual_trpo.toml.
set -euo pipefail
cd "$(dirname "$0")/.."
ITERATIONS=${1:-300}
RUN=runs/quickstart
bash scripts/setup.sh
cargo build --release --workspace --bins
rm -rf "$RUN"
./target/release/learner train --config configs/residual_trpo_scale.toml \
  --iterations "$ITERATIONS" --run-dir "$RUN" --progress-every 5
./target/release/learner plot --runs "$RUN" --out "$RUN/learning_curve.png"
echo "== prior alone (10 episodes)"
./target/release/actor eval --prior-only --config configs/residual_trpo_scale.toml --episodes 10 | tail -n 1
echo "== trained policy (10 episodes, mean action)"
./target/release/actor eval --checkpoint "$RUN/checkpoint.ckpt" --episodes 10 | tail -n 1
echo "learning curve: $RUN/learning_curve.png, metrics: $RUN/metrics.csv"
