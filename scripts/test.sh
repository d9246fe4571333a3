#!/usr/bin/env bash
# Sets everything up, then runs every test: cargo (the pure Rust crates, release mode because the
# physics tests need it) and pytest (the Python package, through the built extension).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
echo "[test] cargo test --release"
cargo test --release --quiet
if [ -f scripts/test_loom.sh ]; then bash scripts/test_loom.sh; fi
echo "[test] pytest"
.venv/bin/python -m pytest -q "$@"
