#!/usr/bin/env bash
# Sets everything up, then runs masac's main job on a small default and writes its plots to out/.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
.venv/bin/masac demo --out out "$@"
