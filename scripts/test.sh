#!/usr/bin/env bash
# Sets everything up, then checks what a reviewer checks, the quick checks first so that they
# fail fast:
#   1. lint and format: ruff check, ruff format --check, cargo fmt --check and
#      cargo clippy -D warnings on every crate (the bindings crate included), and on the pure
#      crates for aarch64 where that target is installed;
#   2. cargo test (the pure Rust crates, release mode because the physics tests need it), the
#      loom models of the replay buffer, and the pure crates' tests for aarch64 under qemu
#      (scripts/test_aarch64.sh, where its tools can be had);
#   3. the docstring examples of the Python package (pytest --doctest-modules python/masac);
#   4. pytest (the Python package through the built extension; tests/test_readme.py runs the
#      Python blocks of README.md and docs/). Arguments go to this pytest call.
# rustfmt and clippy come with rustup (scripts/setup.sh adds them where rustup is present);
# without them their checks are skipped, and the script says so.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
start=$SECONDS
step() { printf '\033[1m[test]\033[0m %s\n' "$*"; }
skipped=()

PY_PATHS=(python tests benchmarks scripts)
step "ruff check"
.venv/bin/ruff check --quiet "${PY_PATHS[@]}"
step "ruff format --check"
.venv/bin/ruff format --check --quiet "${PY_PATHS[@]}"
if cargo fmt --version >/dev/null 2>&1; then
  step "cargo fmt --check"
  cargo fmt --all --check
else
  skipped+=("cargo fmt --check (rustfmt is not installed)")
fi
if cargo clippy --version >/dev/null 2>&1; then
  step "cargo clippy -D warnings"
  # the bindings crate (not a default member) builds against the venv's Python
  PYO3_PYTHON="$PWD/.venv/bin/python" cargo clippy --quiet --workspace --all-targets -- -D warnings
else
  skipped+=("cargo clippy (clippy is not installed)")
fi
# the pure crates on aarch64 (the portable/NEON-less path of ensemble_mlp, no x86 code leaking
# out of its cfg gates), checked where rustup has that target's standard library
if cargo clippy --version >/dev/null 2>&1 && rustup target list --installed 2>/dev/null | grep -qx aarch64-unknown-linux-gnu; then
  step "cargo clippy --target aarch64-unknown-linux-gnu (the pure crates)"
  CARGO_TARGET_DIR=target/aarch64-check cargo clippy --quiet --target aarch64-unknown-linux-gnu \
    -p ensemble_mlp -p ea_buffer -p tracking_task -p parallel_robot -p agile_eye_sim -p delta_sim \
    --all-targets -- -D warnings
else
  skipped+=("cargo clippy on aarch64 (rustup has no aarch64-unknown-linux-gnu target here)")
fi

step "cargo test --release"
cargo test --release --quiet
if [ -f scripts/test_loom.sh ]; then bash scripts/test_loom.sh; fi
# the same pure crates built for aarch64 and run under qemu, where the tools can be had
step "cargo test --release --target aarch64-unknown-linux-gnu (the pure crates, under qemu)"
rc=0
bash scripts/test_aarch64.sh || rc=$?
if [ "$rc" = 3 ]; then
  skipped+=("the pure crates' tests on aarch64 (scripts/test_aarch64.sh says why above)")
elif [ "$rc" != 0 ]; then
  exit "$rc"
fi
step "doctests (python/masac)"
.venv/bin/python -m pytest -q --doctest-modules python/masac
step "pytest"
.venv/bin/python -m pytest -q "$@"

for s in "${skipped[@]}"; do
  printf '\033[1m[test] SKIPPED\033[0m %s\n' "$s"
done
step "all checks passed in $((SECONDS - start)) s (after setup)"
