#!/usr/bin/env bash
# Soak test (not part of the test suite): a fault-free reference run for a third of the
# budget, then the same config and seed trained to the same iteration count while random
# actors are killed -9, stopped and resumed, malformed chunks are sent, and the learner is
# killed -9 twice and resumed. Prints one JSON line (see tests/soak.rs); run output goes
# to runs/soak/ (--out DIR).
#
#   scripts/soak.sh [--minutes M] [--config FILE] [--actors N] [--seed S] [--out DIR]
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh >&2
cargo build --release --bins -p learner -p actor -p system-tests >&2
exec target/release/soak "$@"
