#!/usr/bin/env bash
# The test suite on a fresh machine: MuJoCo setup, the binaries the system tests run,
# then every test of the workspace (release profile: the simulator tests need speed).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
cargo build --release --workspace --bins
cargo test --release --workspace
