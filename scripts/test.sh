#!/usr/bin/env bash
# Builds jointlab and runs every test (unit, command-line, server and browser tests).
set -euo pipefail
cd "$(dirname "$0")/.."
./scripts/build.sh
ctest --test-dir build --output-on-failure -j 2 "$@"
