#!/usr/bin/env bash
# The test suite on a fresh machine: MuJoCo setup, formatting and lint checks, the binaries
# the system tests run, then every test of the workspace (release profile: the simulator
# tests need speed).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
cargo fmt --all -- --check
cargo clippy --release --workspace --all-targets -- -D warnings
# --all-targets: the bins and the test executables in one feature resolution (dev-dependencies
# included), so `cargo test` below reuses every crate instead of building ~100 again
cargo build --release --workspace --all-targets
cargo test --release --workspace
