#!/usr/bin/env bash
# Runs the pure Rust crates' tests for aarch64 (Apple Silicon under Linux, Graviton, Ampere)
# on this x86-64 machine: cross-compiled with Debian's aarch64 gcc as the linker and run under
# qemu's user-mode emulation. There ensemble_mlp has no x86 kernel and runs its portable path,
# the physics runs on aarch64's libm, and every test that compares with a committed figure or
# a float64 reference must hold there too.
#
# What it needs, added where it can be (a failure only skips): the rustup target
# aarch64-unknown-linux-gnu, and, as root with apt-get, Debian's qemu-user,
# gcc-aarch64-linux-gnu and libc6-dev-arm64-cross. Exit status 0: passed; 3: skipped (the
# reason on stderr); anything else: a test failed.
#
#     bash scripts/test_aarch64.sh         # the crates without rapier: the kernels, the buffer,
#                                          # the task and the robot interface (what CI runs)
#     bash scripts/test_aarch64.sh --all   # and the two simulators (rapier's physics under
#                                          # emulation: 18 min here with both cores busy)
set -euo pipefail
cd "$(dirname "$0")/.."

crates=(-p ensemble_mlp -p ea_buffer -p tracking_task -p parallel_robot)
case "${1:-}" in
  --all) crates+=(-p agile_eye_sim -p delta_sim) ;;
  "") ;;
  *) echo "usage: bash scripts/test_aarch64.sh [--all]" >&2; exit 2 ;;
esac
TARGET=aarch64-unknown-linux-gnu
log() { printf '\033[1m[aarch64]\033[0m %s\n' "$*" >&2; }
skip() { log "skipped: $*"; exit 3; }

if ! rustup target list --installed 2>/dev/null | grep -qx "$TARGET"; then
  command -v rustup >/dev/null 2>&1 || skip "no rustup to add the $TARGET target"
  log "adding the $TARGET target"
  timeout 120 rustup target add "$TARGET" >/dev/null 2>&1 || skip "rustup could not add $TARGET"
fi
if ! command -v qemu-aarch64 >/dev/null 2>&1 || ! command -v aarch64-linux-gnu-gcc >/dev/null 2>&1; then
  if command -v apt-get >/dev/null 2>&1 && [ "$(id -u)" = 0 ]; then
    log "installing qemu-user and the aarch64 cross linker (Debian's packages)"
    { timeout 600 apt-get update -qq \
        && DEBIAN_FRONTEND=noninteractive timeout 600 apt-get install -y -qq \
          qemu-user gcc-aarch64-linux-gnu libc6-dev-arm64-cross; } >/dev/null 2>&1 \
      || skip "could not install qemu-user, gcc-aarch64-linux-gnu and libc6-dev-arm64-cross"
  else
    skip "needs qemu-aarch64 and aarch64-linux-gnu-gcc (apt-get install qemu-user gcc-aarch64-linux-gnu libc6-dev-arm64-cross)"
  fi
fi

export CARGO_TARGET_AARCH64_UNKNOWN_LINUX_GNU_LINKER=aarch64-linux-gnu-gcc
export CARGO_TARGET_AARCH64_UNKNOWN_LINUX_GNU_RUNNER="qemu-aarch64 -L /usr/aarch64-linux-gnu"
# its own folder, so that the host's build and the aarch64 one never invalidate each other
export CARGO_TARGET_DIR=target/aarch64-test
log "cargo test --release --target $TARGET ${crates[*]} (under qemu-aarch64)"
cargo test --release --quiet --target "$TARGET" "${crates[@]}"
