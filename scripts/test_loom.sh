#!/usr/bin/env bash
# The loom model tests of the replay buffer's slot protocol (a separate build: --cfg loom).
set -euo pipefail
cd "$(dirname "$0")/.."
echo "[test] loom models (ea_buffer)"
RUSTFLAGS="--cfg loom" CARGO_TARGET_DIR=target/loom cargo test --release --quiet -p ea_buffer --test loom
