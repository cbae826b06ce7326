#!/usr/bin/env bash
# Soak test: SECONDS (default 3600) of mixed load against `jointlab serve --workers 2` on a
# temporary database (short simulate jobs, a few experiments, job documents, list pages,
# plots, JUnit, badges, metrics, event streams), sampling the RSS of the server and each worker
# every 10 s. Prints requests, errors, jobs and each process's RSS; exits 0 only when no request
# failed, every job succeeded and no process grew by more than 5 % after the first 10 minutes
# (after half the run when it is shorter than 20 minutes).
#
#   ./scripts/soak.sh [SECONDS] [--out DIR]
set -euo pipefail
cd "$(dirname "$0")/.."
seconds=3600
if [[ $# -gt 0 && "$1" != --* ]]; then
  seconds="$1"
  shift
fi
[[ -x build/jointlab ]] || ./scripts/build.sh
command -v node >/dev/null || { echo "soak: node is missing (run ./scripts/setup.sh)" >&2; exit 2; }
exec node tests/soak/soak.mjs --binary build/jointlab --seconds "$seconds" "$@"
