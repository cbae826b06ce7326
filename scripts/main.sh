#!/usr/bin/env bash
# The main job: builds jointlab and runs the paper scenario, printing its figures.
set -euo pipefail
cd "$(dirname "$0")/.."
./scripts/build.sh
./build/jointlab run examples/paper-baseline.json
